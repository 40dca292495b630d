"""A library of known reaches in one latent space: where the first guess mu^0 comes from.

Each entry of an `InitialStateLibrary` is a point ``w`` of a `LatentSpace` with the final hand
position ``p`` (m) and velocity ``v`` (m/s) of the reach from ``s = V w + s_bar`` (eq. 24). It is
seeded with

- the learned states' coordinates ``W`` (eq. 20; their reconstructions are rolled out, since a
  reconstruction does not reach where the learned state does), and
- a sweep of the box the search may visit (`sweep_points`: a scrambled Sobol set or a grid over
  the first ``axes`` latent axes, the remaining coordinates 0), rolled out once in one batch and
  shared by every later target,

and it grows as targets are solved (`InitialStateLibrary.extend`): the incremental learning the
paper's Sec. V names as future work.

Prediction of mu^0 for a new target p_d (`InitialStateLibrary.predict`). Entries are ranked by
eq. (32) against p_d, ``gamma1 ||p - p_d||^2 + gamma2 ||v||^2``, so slow entries come first, and
the k best are combined:

- ``"idw"``: inverse-distance weights (eqs. 22-23) with the distance ``sqrt`` of that loss;
- ``"affine"``: a weighted local affine fit ``w ~ a + B (p - p_d)`` (weights: inverse loss),
  evaluated at p_d (``a``);
- ``"linear-model"``: a weighted local affine model of the residuals of eq. (32) against ``w``,
  ``r(w) ~ c + A (w - w_c)``, minimized in the least-squares sense (one Gauss-Newton step on the
  library's data, within the span of the neighbours).

- ``"fold"``: ``"affine"`` over the learned and sweep entries, replaced where the library has
  solved entries near the target by the same fit over solved entries alone (see `predict`):
  solved entries lie off the sweep's plane (they use every latent axis), so a fit that mixes
  them with sweep entries averages two folds of the map from latent coordinates to endpoints.

A fit whose weighted design matrix is ill-conditioned (entries on a line, too few entries) falls
back to ``"idw"`` for that target; `Prediction.fallback` says where.

Saving. `save` writes the entries with the latent space and the run's fingerprint (the training
seed and a SHA-256 of the execution network's weights); `load` refuses a file that is corrupt,
belongs to another run, or to another latent space, with a ValueError saying which.
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass
from pathlib import Path

import torch

from .latent import LatentSpace

__all__ = [
    "SOURCES",
    "build_library",
    "reach_ends",
    "PREDICTIONS",
    "Prediction",
    "InitialStateLibrary",
    "run_fingerprint",
    "sweep_points",
]

SOURCES = ("learned", "sweep", "solved")
"""Where an entry came from (``InitialStateLibrary.source`` holds the index)."""

PREDICTIONS = ("idw", "affine", "linear-model", "fold")
"""Ways to predict mu^0 from the library's entries."""

_FORMAT = "neuromotor.initial_state_library"
_VERSION = 1
_COND_MAX = 1e6  # largest condition number of a weighted fit before the idw fallback
_FOLD_RADIUS_M = 0.01  # "fold": solved entries are used for targets within 10 mm of one
_FOLD_LOCAL = 3.0  # "fold": solved neighbours within 3 solved spacings of the best solved one


def run_fingerprint(exec_net, training_seed: int) -> dict:
    """What ties a library to a trained run: the training seed and its execution network.

    Returns:
        ``{"training_seed": int, "execution_network_sha256": hex str}`` (the hash of the
        execution network's buffers, in order, as float64 bytes).
    """
    h = hashlib.sha256()
    for name, buf in sorted(exec_net.named_buffers()):
        h.update(name.encode())
        h.update(buf.detach().to(device="cpu", dtype=torch.float64).contiguous().numpy().tobytes())
    return {"training_seed": int(training_seed), "execution_network_sha256": h.hexdigest()}


def sweep_points(
    lower: torch.Tensor,
    upper: torch.Tensor,
    n: int,
    kind: str = "sobol",
    axes: int = 2,
    seed: int = 0,
) -> torch.Tensor:
    """Points spread over a box of the latent space, for the library's sweep.

    Args:
        lower, upper: (rho,) corners of the box.
        n: number of points (>= 1); a grid takes ``round(n ** (1 / axes))`` per axis.
        kind: ``"sobol"`` (scrambled Sobol set, ``torch.quasirandom.SobolEngine``) or ``"grid"``.
        axes: latent axes swept (the first ``axes``; the others stay 0), 1 <= axes <= rho.
        seed: seed of the Sobol scrambling.

    Returns:
        (n, rho) float64 points (a grid: ``k ** axes`` points with ``k = round(n ** (1/axes))``).
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"the sweep needs at least 1 point, got {n!r}")
    lower = torch.as_tensor(lower, dtype=torch.float64).reshape(-1)
    upper = torch.as_tensor(upper, dtype=torch.float64).reshape(-1)
    rho = lower.numel()
    if isinstance(axes, bool) or not isinstance(axes, int) or not 1 <= axes <= rho:
        raise ValueError(f"sweep axes must be an integer in [1, {rho}], got {axes!r}")
    if not bool((upper > lower).all()):
        raise ValueError(
            f"the sweep box needs lower < upper, got {lower.tolist()}, {upper.tolist()}"
        )
    if kind == "sobol":
        engine = torch.quasirandom.SobolEngine(axes, scramble=True, seed=seed)
        u = engine.draw(n, dtype=torch.float64)
    elif kind == "grid":
        k = max(1, round(n ** (1.0 / axes)))
        g = torch.linspace(0, 1, k, dtype=torch.float64) if k > 1 else torch.full((1,), 0.5)
        u = torch.cartesian_prod(*([g] * axes)).reshape(-1, axes)
    else:
        raise ValueError(f"sweep kind must be 'sobol' or 'grid', got {kind!r}")
    out = torch.zeros(u.shape[0], rho, dtype=torch.float64)
    out[:, :axes] = lower[:axes] + u * (upper[:axes] - lower[:axes])
    return out


@dataclass(frozen=True, eq=False)
class Prediction:
    """First guesses for m targets.

    Attributes:
        mu0: (m, rho) predicted latent coordinates.
        neighbours: (m, k) indices of the entries used.
        fallback: (m,) bool, True where the fit was ill-conditioned and idw was used.
    """

    mu0: torch.Tensor
    neighbours: torch.Tensor
    fallback: torch.Tensor


@dataclass(frozen=True, eq=False)
class InitialStateLibrary:
    """Known reaches in one latent space (see the module docstring). float64 CPU tensors.

    Attributes:
        latent: the latent space of the coordinates.
        w: (K, rho) latent coordinates of the entries.
        hand_pos_m: (K, 2) final hand position of the reach from each, m.
        hand_vel_mps: (K, 2) final hand velocity, m/s.
        source: (K,) int64 index into `SOURCES`.
        fingerprint: the run the reaches were made with (`run_fingerprint`).
        basis: names of the learned targets the latent space was built from.
        gamma1: eq. (32)'s weight of the position term, used to rank entries.
        gamma2_s2: eq. (32)'s weight of the speed term, s^2.
    """

    latent: LatentSpace
    w: torch.Tensor
    hand_pos_m: torch.Tensor
    hand_vel_mps: torch.Tensor
    source: torch.Tensor
    fingerprint: dict
    basis: tuple[str, ...]
    gamma1: float = 1.0
    gamma2_s2: float = 0.005

    def __post_init__(self) -> None:
        K = self.w.shape[0]
        if self.w.ndim != 2 or self.w.shape[1] != self.latent.rho:
            raise ValueError(
                f"library coordinates must have shape (K, {self.latent.rho}), got "
                f"{tuple(self.w.shape)}"
            )
        for name in ("hand_pos_m", "hand_vel_mps"):
            if getattr(self, name).shape != (K, 2):
                raise ValueError(f"library {name} must have shape ({K}, 2)")
        if self.source.shape != (K,):
            raise ValueError(f"library source must have shape ({K},)")
        for name in ("w", "hand_pos_m", "hand_vel_mps"):
            if not torch.isfinite(getattr(self, name)).all():
                raise ValueError(f"library {name} contains non-finite values")

    # ------------------------------------------------------------------ building
    @classmethod
    def empty(cls, latent: LatentSpace, fingerprint: dict, basis, gamma1=1.0, gamma2_s2=0.005):
        """A library with no entries."""
        z = torch.zeros(0, 2, dtype=torch.float64)
        return cls(
            latent=latent.to(torch.float64),
            w=torch.zeros(0, latent.rho, dtype=torch.float64),
            hand_pos_m=z,
            hand_vel_mps=z.clone(),
            source=torch.zeros(0, dtype=torch.int64),
            fingerprint=dict(fingerprint),
            basis=tuple(basis),
            gamma1=float(gamma1),
            gamma2_s2=float(gamma2_s2),
        )

    def extend(self, w: torch.Tensor, hand_pos_m, hand_vel_mps, source: str) -> InitialStateLibrary:
        """A new library with entries added (the reaches from ``w`` (k, rho) ended at p, v)."""
        if source not in SOURCES:
            raise ValueError(f"source must be one of {SOURCES}, got {source!r}")
        f64 = {"dtype": torch.float64, "device": "cpu"}
        w = torch.as_tensor(w).to(**f64).reshape(-1, self.latent.rho)
        k = w.shape[0]
        return InitialStateLibrary(
            latent=self.latent,
            w=torch.cat([self.w, w]),
            hand_pos_m=torch.cat(
                [self.hand_pos_m, torch.as_tensor(hand_pos_m).to(**f64).reshape(k, 2)]
            ),
            hand_vel_mps=torch.cat(
                [self.hand_vel_mps, torch.as_tensor(hand_vel_mps).to(**f64).reshape(k, 2)]
            ),
            source=torch.cat(
                [self.source, torch.full((k,), SOURCES.index(source), dtype=torch.int64)]
            ),
            fingerprint=self.fingerprint,
            basis=self.basis,
            gamma1=self.gamma1,
            gamma2_s2=self.gamma2_s2,
        )

    @property
    def size(self) -> int:
        """Number of entries."""
        return self.w.shape[0]

    def count(self, source: str) -> int:
        """Number of entries from ``source`` (one of `SOURCES`)."""
        return int((self.source == SOURCES.index(source)).sum())

    def lift(self, latent: LatentSpace) -> InitialStateLibrary:
        """The same entries in a larger latent space whose first axes are this one's.

        PCA axes are nested: the rho-dimensional space of a set of states is the first rho axes
        of any larger one, so an entry keeps its reach with zeros on the new axes.

        Raises:
            ValueError: if ``latent`` does not extend this library's latent space.
        """
        rho = self.latent.rho
        if latent.rho < rho or not _same_axes(self.latent, latent, rho):
            raise ValueError(
                f"a latent space of rho = {latent.rho} does not extend this library's "
                f"(rho = {rho}, basis {','.join(self.basis)})"
            )
        w = torch.zeros(self.size, latent.rho, dtype=torch.float64)
        w[:, :rho] = self.w
        return InitialStateLibrary(
            latent=latent.to(torch.float64),
            w=w,
            hand_pos_m=self.hand_pos_m,
            hand_vel_mps=self.hand_vel_mps,
            source=self.source,
            fingerprint=self.fingerprint,
            basis=self.basis,
            gamma1=self.gamma1,
            gamma2_s2=self.gamma2_s2,
        )

    # ------------------------------------------------------------------ prediction
    def scores(self, targets: torch.Tensor) -> torch.Tensor:
        """(m, K) eq. (32) of every entry against every target, m^2 (lower is better)."""
        targets = torch.as_tensor(targets, dtype=torch.float64)
        d2 = torch.cdist(targets, self.hand_pos_m) ** 2
        return self.gamma1 * d2 + self.gamma2_s2 * (self.hand_vel_mps**2).sum(-1)[None, :]

    def spacing(self) -> float:
        """Median distance from a sweep entry to its nearest neighbour, in scaled coordinates.

        Coordinates are divided by the latent space's learned spread per axis (floored at 1e-3 of
        the widest), so the spacing is comparable across axes. 0 without sweep entries.
        """
        W = self._scaled(self.w[self.source == SOURCES.index("sweep")])
        if W.shape[0] < 2:
            return 0.0
        d = torch.cdist(W, W)
        d.fill_diagonal_(math.inf)
        return float(d.min(dim=1).values.median())

    def _scaled(self, w: torch.Tensor) -> torch.Tensor:
        std = self.latent.coordinate_std.to(torch.float64)
        return w / std.clamp_min(1e-3 * float(std.max()))

    def predict(
        self,
        targets: torch.Tensor,
        method: str = "affine",
        k: int = 8,
        local: float | None = None,
    ) -> Prediction:
        """First guesses mu^0 for new targets (see the module docstring for the methods).

        Args:
            targets: (m, 2) new targets, m.
            method: one of `PREDICTIONS`.
            k: entries combined per target (>= 1; at most the library's size).
            local: keep only entries within ``local`` sweep spacings (`spacing`) of the best
                entry in the latent space, so that entries of other folds of the map from latent
                coordinates to endpoints (which end near the target too) are not averaged in;
                the k best of the 4k best entries that pass are used. None: no such filter.

        Returns:
            The `Prediction`.
        """
        if method not in PREDICTIONS:
            raise ValueError(f"prediction must be one of {PREDICTIONS}, got {method!r}")
        if isinstance(k, bool) or not isinstance(k, int) or k < 1:
            raise ValueError(f"k (entries per prediction) must be an integer >= 1, got {k!r}")
        if local is not None and not (
            isinstance(local, int | float) and math.isfinite(local) and local > 0
        ):
            raise ValueError(f"local must be None or a number > 0 (sweep spacings), got {local!r}")
        if self.size == 0:
            raise ValueError("the library is empty: it has no entries to predict from")
        targets = torch.as_tensor(targets, dtype=torch.float64)
        if targets.ndim != 2 or targets.shape[1] != 2 or targets.shape[0] == 0:
            raise ValueError(f"targets must have shape (m, 2), got {tuple(targets.shape)}")
        k = min(k, self.size)
        if method == "fold":
            return self._fold(targets, k, local)
        s = self.scores(targets)
        if local is not None and self.spacing() > 0:
            K = min(4 * k, self.size)
            s_K, nb_K = torch.topk(s, K, dim=1, largest=False)
            z = self._scaled(self.w[nb_K])  # (m, K, rho)
            far = (z - z[:, :1]).norm(dim=-1) > local * self.spacing()
            s_K = torch.where(far, math.inf, s_K)
            s_k, order = torch.topk(s_K, k, dim=1, largest=False)
            nb = nb_K.gather(1, order)
            valid = torch.isfinite(s_k)
        else:
            s_k, nb = torch.topk(s, k, dim=1, largest=False)  # (m, k), best first
            valid = torch.ones_like(s_k, dtype=torch.bool)
        s_k = torch.where(valid, s_k, s_k[:, :1])
        w_k = self.w[nb]  # (m, k, rho)
        tiny = 1e-18  # m^2: an entry on the target at rest (the d -> 0 limit of eq. 23)
        idw_weights = torch.where(valid, 1.0 / s_k.clamp_min(tiny).sqrt(), 0.0)
        idw = (idw_weights[..., None] * w_k).sum(1) / idw_weights.sum(1, keepdim=True)
        if method == "idw":
            return Prediction(idw, nb, torch.zeros(len(targets), dtype=torch.bool))
        weight = torch.where(valid, 1.0 / s_k.clamp_min(tiny), 0.0)
        weight = weight / weight.max(dim=1, keepdim=True).values  # (m, k), best = 1
        if method == "affine":
            X = torch.cat(
                [torch.ones_like(s_k)[..., None], self.hand_pos_m[nb] - targets[:, None]], -1
            )
            coef, ok = _weighted_lstsq(X, w_k, weight)  # (m, 3, rho)
            mu0 = coef[:, 0]
        else:  # linear-model
            mu0, ok = self._linear_model(targets, nb, w_k, weight)
        ok = ok & torch.isfinite(mu0).all(-1)
        mu0 = torch.where(ok[:, None], mu0, idw)
        return Prediction(mu0, nb, ~ok)

    def _subset(self, mask: torch.Tensor) -> InitialStateLibrary:
        return InitialStateLibrary(
            latent=self.latent,
            w=self.w[mask],
            hand_pos_m=self.hand_pos_m[mask],
            hand_vel_mps=self.hand_vel_mps[mask],
            source=self.source[mask],
            fingerprint=self.fingerprint,
            basis=self.basis,
            gamma1=self.gamma1,
            gamma2_s2=self.gamma2_s2,
        )

    def _fold(self, targets: torch.Tensor, k: int, local: float | None) -> Prediction:
        """The ``"fold"`` prediction: the sweep's fit, or the solved entries' fit near them.

        1. ``"affine"`` over the learned and sweep entries (``local`` sweep spacings).
        2. Where the best solved entry by eq. (32) ends within 10 mm of the target, the same
           weighted affine fit over the k best solved entries that lie within 3 *solved*
           spacings (the median distance between solved entries in the scaled latent space)
           of it, if at least 3 pass and the fit is well conditioned.
        """
        solved = self.source == SOURCES.index("solved")
        idx_base = (~solved).nonzero().squeeze(-1)
        if idx_base.numel() == 0:
            raise ValueError("the 'fold' prediction needs learned or sweep entries")
        base = self._subset(~solved).predict(targets, "affine", min(k, idx_base.numel()), local)
        mu0, nb, fallback = base.mu0, idx_base[base.neighbours], base.fallback
        idx_solved = solved.nonzero().squeeze(-1)
        if idx_solved.numel() < 3:
            return Prediction(mu0, nb, fallback)
        S = self._subset(solved)
        W = S._scaled(S.w)
        d = torch.cdist(W, W)
        d.fill_diagonal_(math.inf)
        spacing = float(d.min(dim=1).values.median())
        kk = min(k, S.size)
        s = S.scores(targets)
        K = min(4 * kk, S.size)
        s_K, nb_K = torch.topk(s, K, dim=1, largest=False)
        z = S._scaled(S.w[nb_K])  # (m, K, rho)
        s_K = torch.where((z - z[:, :1]).norm(dim=-1) > _FOLD_LOCAL * spacing, math.inf, s_K)
        s_k, order = torch.topk(s_K, kk, dim=1, largest=False)
        nb_s = nb_K.gather(1, order)
        valid = torch.isfinite(s_k)
        s_k = torch.where(valid, s_k, s_k[:, :1])
        weight = torch.where(valid, 1.0 / s_k.clamp_min(1e-18), 0.0)  # by eq. (32): residual
        weight = weight / weight.max(dim=1, keepdim=True).values
        X = torch.cat([torch.ones_like(s_k)[..., None], S.hand_pos_m[nb_s] - targets[:, None]], -1)
        coef, ok = _weighted_lstsq(X, S.w[nb_s], weight)
        near = (S.hand_pos_m[nb_s[:, 0]] - targets).norm(dim=-1) < _FOLD_RADIUS_M
        use = ok & near & (valid.sum(1) >= 3) & torch.isfinite(coef[:, 0]).all(-1)
        mu0 = torch.where(use[:, None], coef[:, 0], mu0)
        if kk == nb.shape[1]:
            nb = torch.where(use[:, None], idx_solved[nb_s], nb)
        return Prediction(mu0, nb, fallback & ~use)

    def _residuals(self, pos: torch.Tensor, vel: torch.Tensor, targets: torch.Tensor):
        return torch.cat(
            [math.sqrt(self.gamma1) * (pos - targets), math.sqrt(self.gamma2_s2) * vel], -1
        )

    def _linear_model(self, targets, nb, w_k, weight):
        """Gauss-Newton on a local affine model of eq. (32)'s residuals fitted to the entries."""
        r_k = self._residuals(self.hand_pos_m[nb], self.hand_vel_mps[nb], targets[:, None])
        w_c = (weight[..., None] * w_k).sum(1) / weight.sum(1, keepdim=True)  # (m, rho)
        X = torch.cat([torch.ones_like(weight)[..., None], w_k - w_c[:, None]], -1)
        coef, ok = _weighted_lstsq(X, r_k, weight)  # (m, 1 + rho, 4)
        c, A = coef[:, 0], coef[:, 1:].transpose(1, 2)  # (m, 4), (m, 4, rho)
        dw = torch.linalg.lstsq(A, -c.unsqueeze(-1)).solution.squeeze(-1)
        # stay within the neighbourhood the model was fitted on
        reach = torch.where(weight > 0, (w_k - w_c[:, None]).norm(dim=-1), 0.0).max(dim=1).values
        norm = dw.norm(dim=-1).clamp_min(1e-300)
        dw = dw * torch.clamp(reach / norm, max=1.0)[:, None]
        return w_c + dw, ok

    # ------------------------------------------------------------------ files
    def save(self, path: str | Path) -> Path:
        """Write the library (entries, latent space, fingerprint) to ``path`` (torch format)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        lat = self.latent
        data = {
            "format": _FORMAT,
            "version": _VERSION,
            "fingerprint": dict(self.fingerprint),
            "basis": list(self.basis),
            "gamma1": self.gamma1,
            "gamma2_s2": self.gamma2_s2,
            "latent": {
                "mean": lat.mean,
                "V": lat.V,
                "W": lat.W,
                "eigenvalues": lat.eigenvalues,
                "total_variance": lat.total_variance,
            },
            "w": self.w,
            "hand_pos_m": self.hand_pos_m,
            "hand_vel_mps": self.hand_vel_mps,
            "source": self.source,
        }
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")  # processes may share a path
        torch.save(data, tmp)
        tmp.replace(path)
        return path

    @classmethod
    def load(
        cls, path: str | Path, latent: LatentSpace | None = None, fingerprint: dict | None = None
    ) -> InitialStateLibrary:
        """Read a library written by `save`, checked against the run and latent space in use.

        Args:
            path: the file.
            latent: the latent space the search uses; the library's must be the same (same
                basis, dimension and axes). None: not checked.
            fingerprint: the run in use (`run_fingerprint`); None: not checked.

        Raises:
            ValueError: a missing or corrupt file, a library of another run, or of another
                latent space.
        """
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"library file {str(path)!r} does not exist")
        try:
            data = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as exc:  # noqa: BLE001 - any unreadable file is corrupt
            raise ValueError(
                f"library file {str(path)!r} is corrupt or not a library: {exc}"
            ) from None
        if not isinstance(data, dict) or data.get("format") != _FORMAT:
            raise ValueError(f"library file {str(path)!r} is not an initial-state library")
        if data.get("version") != _VERSION:
            raise ValueError(
                f"library file {str(path)!r} has format version {data.get('version')!r}; this "
                f"version reads {_VERSION}"
            )
        try:
            lat = data["latent"]
            stored = LatentSpace(
                **{
                    k: lat[k].to(torch.float64)
                    for k in ("mean", "V", "W", "eigenvalues", "total_variance")
                }
            )
            lib = cls(
                latent=stored,
                w=data["w"].to(torch.float64),
                hand_pos_m=data["hand_pos_m"].to(torch.float64),
                hand_vel_mps=data["hand_vel_mps"].to(torch.float64),
                source=data["source"].to(torch.int64),
                fingerprint=dict(data["fingerprint"]),
                basis=tuple(data["basis"]),
                gamma1=float(data["gamma1"]),
                gamma2_s2=float(data["gamma2_s2"]),
            )
        except (KeyError, TypeError, AttributeError, ValueError, RuntimeError) as exc:
            raise ValueError(f"library file {str(path)!r} is corrupt: {exc}") from None
        if fingerprint is not None and lib.fingerprint != dict(fingerprint):
            raise ValueError(
                f"library file {str(path)!r} belongs to another run (training seed "
                f"{lib.fingerprint.get('training_seed')}, execution network "
                f"{str(lib.fingerprint.get('execution_network_sha256'))[:12]}); this run has "
                f"training seed {fingerprint.get('training_seed')}, execution network "
                f"{str(fingerprint.get('execution_network_sha256'))[:12]}"
            )
        if latent is not None and not (
            latent.rho == stored.rho
            and latent.state_dim == stored.state_dim
            and _same_axes(stored, latent, stored.rho)
        ):
            raise ValueError(
                f"library file {str(path)!r} belongs to another latent space (basis "
                f"{','.join(lib.basis)}, rho = {stored.rho}); this search uses rho = {latent.rho} "
                "with a different basis or axes"
            )
        return lib


def _same_axes(a: LatentSpace, b: LatentSpace, rho: int, rtol: float = 1e-5) -> bool:
    """True if ``b``'s first ``rho`` axes and its mean are ``a``'s (to ``rtol`` of their scale)."""
    if a.state_dim != b.state_dim:
        return False
    mean_a, mean_b = a.mean.to(torch.float64), b.mean.to(torch.float64)
    Va, Vb = a.V[:, :rho].to(torch.float64), b.V[:, :rho].to(torch.float64)
    scale = float(mean_a.abs().max()) + 1.0
    return bool(
        (mean_a - mean_b).abs().max() <= rtol * scale and (Va - Vb).abs().max() <= 10 * rtol
    )


def _weighted_lstsq(X: torch.Tensor, Y: torch.Tensor, weight: torch.Tensor):
    """Batched weighted least squares ``Y ~ X coef``; (coef, well-conditioned mask).

    Args:
        X: (m, k, q) designs, Y: (m, k, d) responses, weight: (m, k) non-negative weights.

    Returns:
        coef (m, q, d) and ok (m,) bool: the weighted design has rank q and condition number
        below ``_COND_MAX``.
    """
    sw = weight.clamp_min(0).sqrt()[..., None]
    Xw, Yw = X * sw, Y * sw
    q = X.shape[-1]
    if X.shape[1] < q:
        return torch.zeros(X.shape[0], q, Y.shape[-1], dtype=X.dtype), torch.zeros(
            X.shape[0], dtype=torch.bool
        )
    # column scaling so that the condition number measures geometry, not units
    col = Xw.norm(dim=1, keepdim=True).clamp_min(1e-300)
    sv = torch.linalg.svdvals(Xw / col)
    ok = sv[:, -1] > sv[:, 0] / _COND_MAX
    coef = torch.linalg.lstsq(Xw / col, Yw).solution / col.transpose(1, 2)
    return coef, ok


def reach_ends(reacher, latent: LatentSpace, W: torch.Tensor, batch_rows: int | None = None):
    """Final hand position (B, 2) m and velocity (B, 2) m/s of reaches from latent points W.

    One batched rollout, or calls of exactly ``batch_rows`` rows (for a compiled plant).
    """
    from .problem import outcome_in_batches

    ref = next(reacher.exec_net.buffers())
    lat = latent.to(dtype=ref.dtype, device=ref.device)
    x = lat.decode(W.to(dtype=ref.dtype, device=ref.device))
    with torch.no_grad():
        o = outcome_in_batches(reacher, x, torch.zeros(W.shape[0], 2, dtype=ref.dtype,
                                                       device=ref.device), batch_rows)  # fmt: skip
    cpu = {"device": "cpu", "dtype": torch.float64}
    return o.hand_pos.to(**cpu), o.hand_vel.to(**cpu)


def build_library(
    reacher,
    latent: LatentSpace,
    fingerprint: dict,
    basis,
    sweep: int,
    box: tuple[torch.Tensor, torch.Tensor],
    kind: str = "sobol",
    axes: int = 2,
    seed: int = 0,
    batch_rows: int | None = None,
) -> InitialStateLibrary:
    """A library seeded with the learned coordinates and a sweep of ``box``, one batched rollout.

    Args:
        reacher: the run's `Reacher`.
        latent: the latent space (its ``W`` are the learned coordinates).
        fingerprint: the run's `run_fingerprint`.
        basis: names of the learned targets of ``latent``.
        sweep: number of sweep points (>= 1), see `sweep_points`.
        box: (lower, upper) corners of the swept box, each (rho,).
        kind, axes, seed: as for `sweep_points` (``axes`` is capped at rho).
        batch_rows: as for `reach_ends`.

    Returns:
        The library: ``n`` learned entries, then the sweep's.
    """
    lat = latent.to(torch.float64)
    points = sweep_points(box[0], box[1], sweep, kind, min(axes, lat.rho), seed)
    W = torch.cat([lat.W, points])
    pos, vel = reach_ends(reacher, lat, W, batch_rows)
    n = lat.n_states
    task = reacher.task
    lib = InitialStateLibrary.empty(lat, fingerprint, basis, task.gamma1, task.gamma2_s2)
    lib = lib.extend(W[:n], pos[:n], vel[:n], "learned")
    return lib.extend(W[n:], pos[n:], vel[n:], "sweep")
