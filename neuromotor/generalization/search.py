"""Search of the latent space for new targets: initialization (eqs. 22-23) and CMA-ES (eqs. 21-30).

Algorithm 1 of the paper, for m new targets at once:

1. initialize the CMA-ES mean ``mu^0`` of each target by inverse-distance weighting of the
   learned coordinates (eqs. 22-23; `initial_latent`), or by the mean of the learned
   coordinates (Fig. 11; `mean_initialization`), or at random (Fig. 10;
   `random_initialization`);
2. run one CMA-ES per target for a fixed number of iterations (`CMAESSearch`), evaluating the
   candidates of all targets in one call of the loss per iteration, so that the caller can
   decode them with eq. (24) and roll them out as one batch.

The CMA-ES updates (eqs. 25-30) are pycma's (``cma.CMAEvolutionStrategy``, default parameters
apart from the population size). Randomness: each target's strategy draws its normal samples
from its own ``numpy.random.Generator`` (pycma's ``randn`` option) seeded from
``CMAESSearch.seed`` through ``numpy.random.SeedSequence``; pycma's own seeding of NumPy's global
generator is switched off, and the global state is saved and restored around every pycma call,
so a search neither depends on nor changes ``numpy.random``'s global state.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import torch

__all__ = [
    "NearestFarthest",
    "AllLearned",
    "inverse_distance_weights",
    "initial_latent",
    "mean_initialization",
    "random_initialization",
    "CMAESSearch",
    "SearchResult",
]


# --------------------------------------------------------------------------- selection


@dataclass(frozen=True)
class NearestFarthest:
    """Select, for each new target, its nearest and its farthest learned targets.

    The paper's choice (Sec. IV-B1) is the two nearest and the two farthest of the eight learned
    targets on the circle, so that the selected targets nearly always form a convex polygon
    around the new target. When ``n_nearest + n_farthest`` exceeds the number of learned targets
    the two groups overlap and the selection is their union (e.g. all four of four). Ties in
    distance go to the learned target listed first.

    Attributes:
        n_nearest: number of nearest learned targets, >= 0.
        n_farthest: number of farthest learned targets, >= 0.
    """

    n_nearest: int = 2
    n_farthest: int = 2

    def __post_init__(self):
        for name in ("n_nearest", "n_farthest"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
        if self.n_nearest + self.n_farthest < 1:
            raise ValueError("NearestFarthest must select at least one learned target")

    def mask(self, distances: torch.Tensor) -> torch.Tensor:
        """Selected learned targets.

        Args:
            distances: (m, n) distances from each new target to each learned target, m.

        Returns:
            (m, n) bool, True where the learned target is selected.
        """
        n = distances.shape[1]
        order = torch.argsort(distances, dim=1, stable=True)
        rank = torch.argsort(order, dim=1)  # rank 0 = nearest
        return (rank < self.n_nearest) | (rank >= n - self.n_farthest)


@dataclass(frozen=True)
class AllLearned:
    """Select every learned target (plain inverse-distance weighting over all of them)."""

    def mask(self, distances: torch.Tensor) -> torch.Tensor:
        """(m, n) all-True selection for (m, n) distances."""
        return torch.ones_like(distances, dtype=torch.bool)


def _check_points(x, name: str, dim: int | None = None) -> torch.Tensor:
    if not isinstance(x, torch.Tensor):
        raise ValueError(f"{name} must be a torch.Tensor, got {type(x)!r}")
    if x.ndim != 2:
        raise ValueError(f"{name} must have shape (count, dim), got shape {tuple(x.shape)}")
    if x.shape[0] == 0:
        raise ValueError(f"{name} is empty (shape {tuple(x.shape)}); give at least one row")
    if dim is not None and x.shape[1] != dim:
        raise ValueError(f"{name} must have {dim} columns, got shape {tuple(x.shape)}")
    if not torch.is_floating_point(x):
        raise ValueError(f"{name} must be a floating-point tensor, got dtype {x.dtype}")
    if not torch.isfinite(x).all():
        raise ValueError(f"{name} contains non-finite values (NaN or inf)")
    return x


# --------------------------------------------------------------------------- initialization


def inverse_distance_weights(
    new_targets: torch.Tensor,
    learned_targets: torch.Tensor,
    selection: NearestFarthest | AllLearned = NearestFarthest(),
    coincidence_tol_m: float = 1e-12,
) -> torch.Tensor:
    """Inverse-distance weights of the selected learned targets for each new target (eq. 23).

    ``a_k = d_k^-1 / sum_j d_j^-1`` over the selected learned targets; unselected ones get 0.
    A new target within ``coincidence_tol_m`` of a selected learned target (the limit d -> 0)
    gets weight 1 on it (shared equally if several coincide), without dividing by zero.

    Args:
        new_targets: (m, 2) new target positions, m.
        learned_targets: (n, 2) learned target positions, m.
        selection: which learned targets enter the weighting; the default is the paper's
            `NearestFarthest` (2 nearest, 2 farthest).
        coincidence_tol_m: distance below which a new target counts as at a learned one, m.

    Returns:
        (m, n) weights, non-negative, each row summing to one.
    """
    _check_points(learned_targets, "learned_targets")
    _check_points(new_targets, "new_targets", dim=learned_targets.shape[1])
    if not isinstance(selection, (NearestFarthest, AllLearned)):
        raise ValueError(
            f"selection must be NearestFarthest(...) or AllLearned(), got {selection!r}"
        )
    if not (coincidence_tol_m >= 0 and math.isfinite(coincidence_tol_m)):
        raise ValueError(f"coincidence_tol_m must be finite and >= 0, got {coincidence_tol_m}")
    learned = learned_targets.to(new_targets.dtype)
    d = torch.cdist(new_targets, learned)  # (m, n), d_k
    selected = selection.mask(d)
    at_learned = selected & (d <= coincidence_tol_m)
    coincides = at_learned.any(dim=1, keepdim=True)
    inv_d = torch.where(selected & ~at_learned, 1.0 / d.clamp_min(coincidence_tol_m), 0.0)
    raw = torch.where(coincides, at_learned.to(d.dtype), inv_d)
    return raw / raw.sum(dim=1, keepdim=True)  # eq. (23)


def initial_latent(
    new_targets: torch.Tensor,
    learned_targets: torch.Tensor,
    learned_W: torch.Tensor,
    selection: NearestFarthest | AllLearned = NearestFarthest(),
) -> torch.Tensor:
    """Initial CMA-ES mean of each new target by inverse-distance weighting (eqs. 22-23).

    Args:
        new_targets: (m, 2) new target positions, m.
        learned_targets: (n, 2) learned target positions, m, in the order of ``learned_W``.
        learned_W: (n, rho) latent coordinates of the learned states (`LatentSpace.W`).
        selection: selection of learned targets, see `inverse_distance_weights`.

    Returns:
        (m, rho) ``mu^0 = sum_k a_k w^(k)``, in ``learned_W``'s dtype.
    """
    _check_points(learned_W, "learned_W")
    if learned_W.shape[0] != learned_targets.shape[0]:
        raise ValueError(
            f"learned_W has {learned_W.shape[0]} rows but learned_targets has "
            f"{learned_targets.shape[0]}; they must describe the same learned states"
        )
    a = inverse_distance_weights(new_targets, learned_targets, selection)
    return a.to(learned_W.dtype) @ learned_W  # eq. (22)


def mean_initialization(m: int, learned_W: torch.Tensor) -> torch.Tensor:
    """Every target starts at the mean of the learned coordinates (Fig. 11's initialization).

    With W from `LatentSpace.fit` this mean is zero (the states are centred).

    Args:
        m: number of new targets, >= 1.
        learned_W: (n, rho) latent coordinates of the learned states.

    Returns:
        (m, rho) copies of the mean learned coordinate.
    """
    _check_count(m)
    _check_points(learned_W, "learned_W")
    return learned_W.mean(dim=0).expand(m, -1).clone()


def random_initialization(
    m: int, learned_W: torch.Tensor, generator: torch.Generator
) -> torch.Tensor:
    """Random initial means, uniform in the bounding box of the learned coordinates (Fig. 10).

    Each coordinate is drawn independently and uniformly between the minimum and the maximum of
    the learned coordinates along that latent axis.

    Args:
        m: number of new targets, >= 1.
        learned_W: (n, rho) latent coordinates of the learned states.
        generator: CPU ``torch.Generator`` supplying the randomness.

    Returns:
        (m, rho) initial means, in ``learned_W``'s dtype and device.
    """
    _check_count(m)
    _check_points(learned_W, "learned_W")
    if not isinstance(generator, torch.Generator):
        raise ValueError(f"generator must be a torch.Generator, got {type(generator)!r}")
    lo = learned_W.min(dim=0).values
    hi = learned_W.max(dim=0).values
    u = torch.rand(
        (m, learned_W.shape[1]), generator=generator, dtype=learned_W.dtype, device="cpu"
    ).to(learned_W.device)
    return lo + u * (hi - lo)


def _check_count(m) -> None:
    if isinstance(m, bool) or not isinstance(m, int) or m < 1:
        raise ValueError(f"the number of targets m must be a positive integer, got {m!r}")


# --------------------------------------------------------------------------- CMA-ES


@dataclass(frozen=True, eq=False)
class SearchResult:
    """Outcome of `CMAESSearch.run` for m targets (float64 CPU tensors).

    Attributes:
        w_best: (m, rho) best candidate evaluated for each target, ``w*``.
        loss_best: (m,) its loss.
        mean_final: (m, rho) each strategy's final mean (pycma's ``xfavorite``).
        sigma_final: (m,) each strategy's final step size (relative to ``scale``).
        mu0: (m, rho) the initial means.
        candidates: (iterations, m, popsize, rho) every candidate evaluated.
        losses: (iterations, m, popsize) their losses.
        evaluations: (m,) int64 loss evaluations per target (iterations * popsize).
    """

    w_best: torch.Tensor
    loss_best: torch.Tensor
    mean_final: torch.Tensor
    sigma_final: torch.Tensor
    mu0: torch.Tensor
    candidates: torch.Tensor
    losses: torch.Tensor
    evaluations: torch.Tensor

    @property
    def iteration_best_loss(self) -> torch.Tensor:
        """(iterations, m) the lowest loss among each iteration's candidates, per target."""
        return self.losses.min(dim=-1).values

    @property
    def best_loss_so_far(self) -> torch.Tensor:
        """(iterations, m) the lowest loss found up to and including each iteration."""
        return torch.cummin(self.iteration_best_loss, dim=0).values


LossFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


@dataclass(frozen=True)
class CMAESSearch:
    """Lock-step CMA-ES over the latent coordinates of m targets (eqs. 21-30, Algorithm 1).

    Every iteration asks each target's strategy for ``popsize`` candidates (eq. 21), stacks all
    ``m * popsize`` of them, calls the loss once on the whole stack, and tells each strategy its
    own losses (eqs. 25-30). The number of iterations is fixed, as in the paper (pycma's stopping
    criteria are not consulted).

    Step size. ``sigma0`` is relative: the initial standard deviation of the candidates along
    latent axis i is ``sigma0 * scale_i``, with ``scale`` given to `run` (pass
    ``LatentSpace.coordinate_std``, the spread of the learned coordinates along each axis; it is
    given to pycma as ``CMA_stds``). The default 0.3 starts the search within about a third of
    the learned states' spread around ``mu^0``, which is where the inverse-distance estimate is
    expected to be; CMA-ES's step-size control (eqs. 29-30) enlarges it if needed.

    Attributes:
        popsize: candidates per target and iteration, lambda (the paper's 10), >= 2.
        iterations: number of CMA-ES iterations (the paper's 10), >= 1.
        sigma0: initial step size relative to ``scale``, > 0.
        seed: integer seed of the per-target sample generators.
    """

    popsize: int = 10
    iterations: int = 10
    sigma0: float = 0.3
    seed: int = 0

    def __post_init__(self):
        if isinstance(self.popsize, bool) or not isinstance(self.popsize, int) or self.popsize < 2:
            raise ValueError(f"popsize must be an integer >= 2, got {self.popsize!r}")
        if (
            isinstance(self.iterations, bool)
            or not isinstance(self.iterations, int)
            or self.iterations < 1
        ):
            raise ValueError(f"iterations must be an integer >= 1, got {self.iterations!r}")
        if not (isinstance(self.sigma0, (int, float)) and math.isfinite(self.sigma0)):
            raise ValueError(f"sigma0 must be a finite number > 0, got {self.sigma0!r}")
        if self.sigma0 <= 0:
            raise ValueError(f"sigma0 must be > 0, got {self.sigma0!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")

    def run(
        self,
        loss_fn: LossFn,
        mu0: torch.Tensor,
        scale: float | torch.Tensor | None = None,
        bounds: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> SearchResult:
        """Search the latent coordinates of m targets.

        Args:
            loss_fn: called once per iteration as ``loss_fn(W, target_index)`` with
                ``W: (m * popsize, rho)`` float64 CPU candidates, target-major (rows
                ``j * popsize .. (j + 1) * popsize - 1`` belong to target j), and
                ``target_index: (m * popsize,)`` int64 target of each row; it returns
                ``(m * popsize,)`` finite losses (tensor or array-like) to minimize, e.g.
                eq. (32) after decoding with eq. (24) and one batched rollout.
            mu0: (m, rho) initial means ``mu^0``.
            scale: latent scale, a positive float or (rho,) positive tensor (per axis);
                None means 1. ``LatentSpace.coordinate_std`` is the natural choice for
                rho < n; with rho = n its last entry is ~0 (no learned variance), so pass a
                float instead.
            bounds: optional ``(lower, upper)``, each (rho,): a box every candidate stays in
                (pycma's ``bounds`` option, whose default boundary handling maps candidates
                into the box smoothly); every ``mu0`` must lie inside it. None: unbounded.

        Returns:
            The `SearchResult`.

        Raises:
            ValueError: on an empty or malformed ``mu0``, a bad ``scale`` or ``bounds``, a
                ``mu0`` outside ``bounds``, or a loss of the wrong shape or with non-finite
                values.
        """
        steps = self.steps(mu0, scale, bounds)
        rows = next(steps)
        try:
            while True:
                W, target_index = rows
                rows = steps.send(loss_fn(W, target_index))
        except StopIteration as done:
            return done.value

    def steps(
        self,
        mu0: torch.Tensor,
        scale: float | torch.Tensor | None = None,
        bounds: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> Generator[tuple[torch.Tensor, torch.Tensor], torch.Tensor, SearchResult]:
        """`run` as a generator, for driving several searches in lock step (`run_together`).

        Yields ``(W, target_index)`` once per iteration (as `run` passes them to ``loss_fn``),
        receives their losses through ``send``, and returns the `SearchResult` (as
        ``StopIteration.value``). The arguments are checked before the first yield.
        """
        mu0 = _check_points(mu0, "mu0").detach().to(device="cpu", dtype=torch.float64)
        m, rho = mu0.shape
        stds = _check_scale(scale, rho)
        box = None if bounds is None else _check_bounds(bounds, mu0)
        return self._steps(mu0, stds, box)

    def _steps(self, mu0, stds, box):
        m, rho = mu0.shape
        lam = self.popsize
        seeds = np.random.SeedSequence(self.seed).spawn(m)
        options_base = {
            "popsize": lam,
            "seed": float("nan"),  # no global seeding: samples come from `randn` below
            "verbose": -9,
            "verb_disp": 0,
            "verb_log": 0,
            "CMA_stds": stds.tolist(),
        }
        if box is not None:
            options_base["bounds"] = [box[0].tolist(), box[1].tolist()]
        import cma  # here, not at the top: pycma imports scipy.stats (2 s), which only CMA-ES needs

        with _numpy_global_state_kept():
            strategies = [
                cma.CMAEvolutionStrategy(
                    mu0[j].numpy().copy(),
                    float(self.sigma0),
                    {**options_base, "randn": _randn(np.random.default_rng(seeds[j]))},
                )
                for j in range(m)
            ]
        target_index = torch.arange(m).repeat_interleave(lam)
        candidates = torch.empty(self.iterations, m, lam, rho, dtype=torch.float64)
        losses = torch.empty(self.iterations, m, lam, dtype=torch.float64)
        for g in range(self.iterations):
            with _numpy_global_state_kept():
                asked = [es.ask() for es in strategies]  # eq. (21)
            candidates[g] = torch.from_numpy(np.asarray(asked, dtype=np.float64))
            f = yield candidates[g].reshape(m * lam, rho).clone(), target_index.clone()
            losses[g] = _check_losses(f, m, lam, g).reshape(m, lam)
            with _numpy_global_state_kept():
                for j, es in enumerate(strategies):
                    es.tell(asked[j], losses[g, j].tolist())  # eqs. (25)-(30)
        mean_final = torch.tensor(np.stack([es.mean for es in strategies]))
        sigma_final = torch.tensor([float(es.sigma) for es in strategies])
        flat_losses = losses.permute(1, 0, 2).reshape(m, -1)
        flat_candidates = candidates.permute(1, 0, 2, 3).reshape(m, -1, rho)
        loss_best, idx = flat_losses.min(dim=1)
        w_best = flat_candidates[torch.arange(m), idx]
        return SearchResult(
            w_best=w_best,
            loss_best=loss_best,
            mean_final=mean_final.to(torch.float64),
            sigma_final=sigma_final.to(torch.float64),
            mu0=mu0.clone(),
            candidates=candidates,
            losses=losses,
            evaluations=torch.full((m,), self.iterations * lam, dtype=torch.int64),
        )


@contextmanager
def _numpy_global_state_kept():
    """Restore NumPy's global random state on exit (pycma must not change the caller's)."""
    state = np.random.get_state()  # noqa: NPY002 (the legacy global state is what we guard)
    try:
        yield
    finally:
        np.random.set_state(state)  # noqa: NPY002


def _randn(rng: np.random.Generator) -> Callable[..., np.ndarray]:
    """pycma's ``randn(*shape)`` drawing from a private generator."""

    def randn(*shape: int) -> np.ndarray:
        return rng.standard_normal(shape)

    return randn


def _check_scale(scale, rho: int) -> torch.Tensor:
    if scale is None:
        return torch.ones(rho, dtype=torch.float64)
    if isinstance(scale, (int, float)) and not isinstance(scale, bool):
        stds = torch.full((rho,), float(scale), dtype=torch.float64)
    elif isinstance(scale, torch.Tensor):
        stds = scale.detach().to(device="cpu", dtype=torch.float64).reshape(-1)
        if stds.numel() == 1:
            stds = stds.expand(rho).clone()
        if stds.shape != (rho,):
            raise ValueError(
                f"scale must be a float or a ({rho},) tensor, got shape {tuple(scale.shape)}"
            )
    else:
        raise ValueError(f"scale must be None, a float or a tensor, got {type(scale)!r}")
    if not (torch.isfinite(stds).all() and (stds > 0).all()):
        raise ValueError(f"scale must be finite and > 0 on every axis, got {stds.tolist()}")
    return stds


def _check_bounds(bounds, mu0: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    rho = mu0.shape[1]
    if not isinstance(bounds, (tuple, list)) or len(bounds) != 2:
        raise ValueError(f"bounds must be a pair (lower, upper), got {type(bounds).__name__}")
    lower, upper = (
        torch.as_tensor(b, dtype=torch.float64).detach().cpu().reshape(-1) for b in bounds
    )
    if lower.numel() != rho or upper.numel() != rho:
        raise ValueError(
            f"bounds must be two vectors of length rho={rho}, got {lower.numel()} and "
            f"{upper.numel()}"
        )
    if not (torch.isfinite(lower).all() and torch.isfinite(upper).all()):
        raise ValueError(f"bounds must be finite, got {lower.tolist()} and {upper.tolist()}")
    if not (lower < upper).all():
        raise ValueError(
            f"bounds need lower < upper per axis, got {lower.tolist()}, {upper.tolist()}"
        )
    outside = ((mu0 < lower) | (mu0 > upper)).any(dim=1).nonzero().flatten()
    if outside.numel():
        j = int(outside[0])
        raise ValueError(
            f"mu0 of target {j}, {mu0[j].tolist()}, lies outside the bounds "
            f"[{lower.tolist()}, {upper.tolist()}] ({outside.numel()} target(s) outside)"
        )
    return lower, upper


def _check_losses(f, m: int, lam: int, iteration: int) -> torch.Tensor:
    try:
        f = torch.as_tensor(f).detach().to(device="cpu", dtype=torch.float64)
    except (TypeError, ValueError, RuntimeError) as err:
        raise ValueError(f"loss_fn must return {m * lam} numbers, got {type(f)!r}") from err
    if f.shape != (m * lam,):
        raise ValueError(
            f"loss_fn must return shape ({m * lam},) = (m * popsize,), got {tuple(f.shape)}"
        )
    bad = ~torch.isfinite(f)
    if bad.any():
        rows = bad.nonzero().flatten()[:5].tolist()
        raise ValueError(
            f"loss_fn returned {int(bad.sum())} non-finite losses at iteration {iteration} "
            f"(first rows {rows}); losses must be finite"
        )
    return f
