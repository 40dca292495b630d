"""New targets to reach from a latent space: batched reaches, residuals and Jacobians.

A `LatentProblem` bundles a trained run's `Reacher`, a `LatentSpace` and m new targets. Every
search method scores candidates through it: latent coordinates ``w`` are decoded to initial
states ``s = V w + s_bar`` (eq. 24) and all rows of a call are rolled out as one batch and scored
by ``Reacher.outcome`` (the task's loss, eq. 32 for the paper's task).

Residuals of eq. (32). The loss is a sum of four squares per reach,
``L = ||r||^2`` with ``r = [sqrt(gamma1) (p - p_d), sqrt(gamma2) p_dot]`` (here in mm, so
``L = 1e-6 ||r||^2`` m^2), which is what Levenberg-Marquardt needs. Their Jacobian with respect to
the rho latent coordinates (``(B, 4, rho)``) comes from one of:

- ``"finite-difference"``: forward differences, ``J[:, :, k] = (r(w + h_k e_k) - r(w)) / h_k``,
  the rho shifted copies of every row rolled out in the same batch as ``r(w)`` itself (one call,
  ``1 + rho`` rollouts per row). A shift that would leave the search box is taken backwards.
- ``"forward"``: forward-mode automatic differentiation (``torch.func.jvp``) through the decoding,
  the execution network and the arm, one tangent per latent axis, the rho tangent copies of every
  row batched in one call. Exact to rounding, but on the CPU builds of torch it is many times
  slower than a rollout (docs/experiments/generalization.md gives the measured factor).

Cost is counted in rollout-equivalents: a plain rollout of one row counts 1, a finite-difference
Jacobian ``1 + rho`` per row, a forward-mode Jacobian ``FORWARD_MODE_COST * rho`` per row.
"""

from __future__ import annotations

import math

import torch

from ..rollout import Outcome, Reacher
from ..units import MM
from .latent import LatentSpace

__all__ = ["JACOBIANS", "FORWARD_MODE_COST", "LatentProblem", "outcome_in_batches"]

JACOBIANS = ("finite-difference", "forward")
"""Ways to compute the Jacobian of the residuals with respect to the latent coordinates."""

FORWARD_MODE_COST = 28.0
"""Wall time of one forward-mode tangent (jvp) rollout over one plain rollout of the same rows,
measured with ``benchmarks/generalization_throughput.py`` (torch 2.13 CPU, one thread): forward-mode
automatic differentiation falls into slow paths for every operation that mixes a dual and a plain
tensor, which the plant does at every step."""


FIELDS = tuple(Outcome.__dataclass_fields__)  # trajectory_loss is None for eq. (32) alone


def outcome_in_batches(
    reacher: Reacher, x_e0: torch.Tensor, targets: torch.Tensor, batch_rows: int | None = None
) -> Outcome:
    """``reacher.outcome`` of every row, in calls of exactly ``batch_rows`` rows (None: one call).

    The last call is padded with copies of its first row, so that a plant compiled for one batch
    size (``Arm.compile``, ``dynamic=False``) is compiled once for all the calls.
    """
    B = x_e0.shape[0]
    if batch_rows is None or B == batch_rows:
        return reacher.outcome(x_e0, targets)
    parts = []
    for i in range(0, B, batch_rows):
        x, t = x_e0[i : i + batch_rows], targets[i : i + batch_rows]
        k = x.shape[0]
        if k < batch_rows:
            x = torch.cat([x, x[:1].expand(batch_rows - k, -1)])
            t = torch.cat([t, t[:1].expand(batch_rows - k, -1)])
        o = reacher.outcome(x, t)
        parts.append({f: getattr(o, f) for f in FIELDS})  # padded rows cut at the end
    return Outcome(
        *(None if parts[0][f] is None else torch.cat([p[f] for p in parts])[:B] for f in FIELDS)
    )


class LatentProblem:
    """m new targets, a latent space and the run that reaches them (see the module docstring).

    Args:
        reacher: the trained run's `Reacher` (task, execution network, arm).
        latent: the latent space the coordinates live in (any dtype; decoded in the network's).
        targets: (m, 2) new targets, m.
        batch_rows: roll out in calls of exactly this many rows (`outcome_in_batches`; for a
            compiled plant), None: every call as it comes.

    Attributes:
        rollouts: rollout-equivalents spent so far, per target (m,) float64 (see the module
            docstring for what each call costs).
        calls: number of rows of each batched call, in order.
    """

    def __init__(
        self,
        reacher: Reacher,
        latent: LatentSpace,
        targets: torch.Tensor,
        batch_rows: int | None = None,
    ) -> None:
        if not isinstance(reacher, Reacher):
            raise ValueError(f"reacher must be a Reacher, got {type(reacher).__name__}")
        if not isinstance(latent, LatentSpace):
            raise ValueError(f"latent must be a LatentSpace, got {type(latent).__name__}")
        if not (torch.is_tensor(targets) and targets.ndim == 2 and targets.shape[1] == 2):
            got = tuple(targets.shape) if torch.is_tensor(targets) else type(targets).__name__
            raise ValueError(f"targets must have shape (m, 2) in m, got {got}")
        if targets.shape[0] == 0:
            raise ValueError("targets is empty: give at least one new target")
        ref = next(reacher.exec_net.buffers())
        if latent.state_dim != ref.shape[-1]:
            raise ValueError(
                f"the latent space decodes states of dimension {latent.state_dim}, the execution "
                f"network has {ref.shape[-1]} neurons"
            )
        if batch_rows is not None and (
            isinstance(batch_rows, bool) or not isinstance(batch_rows, int) or batch_rows < 1
        ):
            raise ValueError(f"batch_rows must be None or an integer >= 1, got {batch_rows!r}")
        self.batch_rows = batch_rows
        self.reacher = reacher
        self.latent = latent.to(torch.float64)
        self.dtype, self.device = ref.dtype, ref.device
        self._latent_net = latent.to(dtype=self.dtype, device=self.device)
        self.targets = targets.detach().to(device="cpu", dtype=torch.float64)
        self._targets_net = self.targets.to(dtype=self.dtype, device=self.device)
        task = reacher.task
        self._scale = torch.tensor(
            [math.sqrt(task.gamma1)] * 2 + [math.sqrt(task.gamma2_s2)] * 2,
            dtype=self.dtype,
            device=self.device,
        )
        self.rollouts = torch.zeros(self.m, dtype=torch.float64)
        self.calls: list[int] = []
        self._log: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = []

    @property
    def m(self) -> int:
        """Number of new targets."""
        return self.targets.shape[0]

    @property
    def rho(self) -> int:
        """Latent dimension."""
        return self.latent.rho

    def _count(self, target_index: torch.Tensor, per_row: float) -> None:
        self.rollouts += per_row * torch.bincount(target_index, minlength=self.m).to(torch.float64)

    def _index(self, W: torch.Tensor, target_index) -> tuple[torch.Tensor, torch.Tensor]:
        if not (torch.is_tensor(W) and W.ndim == 2 and W.shape[1] == self.rho):
            got = tuple(W.shape) if torch.is_tensor(W) else type(W).__name__
            raise ValueError(f"latent coordinates must have shape (B, {self.rho}), got {got}")
        if not torch.isfinite(W).all():
            raise ValueError("latent coordinates contain non-finite values")
        idx = torch.as_tensor(target_index, dtype=torch.int64).reshape(-1).cpu()
        if idx.shape[0] != W.shape[0] or (idx < 0).any() or (idx >= self.m).any():
            raise ValueError(
                f"target_index must give one target in [0, {self.m}) per row ({W.shape[0]})"
            )
        return W, idx

    def outcome(self, W: torch.Tensor, target_index) -> Outcome:
        """Reaches from latent coordinates, one batched rollout (``Reacher.outcome``).

        Args:
            W: (B, rho) latent coordinates.
            target_index: (B,) int, the target of each row.

        Returns:
            The `Outcome` (loss m^2, error mm, final hand position and velocity), float64 CPU.
        """
        x_e0, goal = self.decode_rows(W, target_index)
        with torch.no_grad():
            o = outcome_in_batches(self.reacher, x_e0, goal, self.batch_rows)
        return self.record(W, target_index, o)

    def decode_rows(self, W: torch.Tensor, target_index) -> tuple[torch.Tensor, torch.Tensor]:
        """Initial states (B, N) (eq. 24) and targets (B, 2) of rows, for ``Reacher.outcome``.

        With `record`, this lets several problems of one run share one batched rollout.
        """
        W, idx = self._index(W, target_index)
        x_e0 = self._latent_net.decode(W.to(dtype=self.dtype, device=self.device))
        return x_e0, self._targets_net[idx.to(self.device)]

    def record(self, W: torch.Tensor, target_index, o: Outcome) -> Outcome:
        """Count and log the reaches ``o`` of rows W; returns them as float64 CPU tensors."""
        W, idx = self._index(W, target_index)
        self._count(idx, 1.0)
        self.calls.append(W.shape[0])
        cpu = {"device": "cpu", "dtype": torch.float64}
        self._log.append((idx, W.detach().to(**cpu).clone(), o.error_mm.detach().to(**cpu)))
        return Outcome(
            o.loss.to(**cpu), o.error_mm.to(**cpu), o.hand_pos.to(**cpu), o.hand_vel.to(**cpu)
        )

    def error_lookup(self) -> dict:
        """``{(target, tuple(w)): final error mm}`` of every row rolled out so far."""
        out = {}
        for idx, W, err in self._log:
            for j, w, e in zip(idx.tolist(), W.tolist(), err.tolist(), strict=True):
                out[(j, tuple(w))] = e
        return out

    def __call__(self, W: torch.Tensor, target_index) -> torch.Tensor:
        """The loss (B,) m^2 of reaches from W (B, rho): the ``loss_fn`` of `CMAESSearch`."""
        return self.outcome(W, target_index).loss

    def _residual_rows(self, o: Outcome, idx: torch.Tensor) -> torch.Tensor:
        r = torch.cat([o.hand_pos - self.targets[idx], o.hand_vel], -1)
        r = r * self._scale.to(torch.float64) / MM  # (B, 4) mm
        _check_loss_is_sum_of_squares(o.loss, r)
        return r

    def residuals(self, W: torch.Tensor, target_index) -> torch.Tensor:
        """Residuals (B, 4) of eq. (32) in mm, ``loss = 1e-6 * (r**2).sum(-1)`` m^2."""
        W, idx = self._index(W, target_index)
        return self._residual_rows(self.outcome(W, idx), idx)

    def residuals_and_jacobian(
        self,
        W: torch.Tensor,
        target_index,
        method: str = "finite-difference",
        step: torch.Tensor | float = 1e-3,
        upper: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Residuals (B, 4) mm and their Jacobian (B, 4, rho) mm per latent unit, one call.

        Args:
            W: (B, rho) latent coordinates (float64).
            target_index: (B,) target of each row.
            method: one of `JACOBIANS`.
            step: finite-difference shift per axis, a float or (rho,) tensor, latent units.
            upper: (rho,) upper corner of the search box: a shift that would pass it is taken
                backwards (finite differences only).
        """
        if method not in JACOBIANS:
            raise ValueError(f"jacobian must be one of {JACOBIANS}, got {method!r}")
        W, idx = self._index(W, target_index)
        W = W.to(torch.float64)
        B, rho = W.shape
        if method == "forward":
            return self._forward_mode(W, idx)
        return self.residuals_and_some_jacobians(
            W, idx, torch.ones(B, dtype=torch.bool), method, step, upper
        )

    def residuals_and_some_jacobians(
        self,
        W: torch.Tensor,
        target_index,
        fresh: torch.Tensor,
        method: str = "finite-difference",
        step: torch.Tensor | float = 1e-3,
        upper: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Residuals (B, 4) mm of every row and the Jacobian (B, 4, rho) of the rows ``fresh``.

        With finite differences, one call: the B rows, then the rho shifted copies of the fresh
        ones (``B + rho * fresh.sum()`` rollouts). The Jacobian of the other rows is 0.

        Args:
            W, target_index, method, step, upper: as for `residuals_and_jacobian`.
            fresh: (B,) bool, the rows whose Jacobian is wanted.
        """
        if method not in JACOBIANS:
            raise ValueError(f"jacobian must be one of {JACOBIANS}, got {method!r}")
        W, idx = self._index(W, target_index)
        W = W.to(torch.float64)
        B, rho = W.shape
        fresh = torch.as_tensor(fresh, dtype=torch.bool).reshape(-1).cpu()
        if fresh.shape != (B,):
            raise ValueError(
                f"fresh must be a (B,) bool mask with B = {B}, got {tuple(fresh.shape)}"
            )
        sel = fresh.nonzero().squeeze(-1)
        J = torch.zeros(B, 4, rho, dtype=torch.float64)
        if method == "forward":
            if bool(fresh.all()):
                return self._forward_mode(W, idx)
            r = self.residuals(W, idx)
            if sel.numel():
                J[sel] = self._forward_mode(W[sel], idx[sel])[1]
            return r, J
        h = torch.as_tensor(step, dtype=torch.float64).expand(rho).clone()
        if not (torch.isfinite(h).all() and (h > 0).all()):
            raise ValueError(f"finite-difference step must be > 0, got {h.tolist()}")
        S = sel.numel()
        H = torch.diag(h).expand(S, rho, rho).clone()  # (S, rho shifts, rho)
        if upper is not None:
            over = (W[sel, None, :] + H) > torch.as_tensor(upper, dtype=torch.float64)
            H = torch.where(over, -H, H)
        rows = torch.cat([W, (W[sel, None, :] + H).reshape(S * rho, rho)])
        rows_idx = torch.cat([idx, idx[sel].repeat_interleave(rho)])
        r_all = self._residual_rows(self.outcome(rows, rows_idx), rows_idx)
        r0 = r_all[:B]
        dr = r_all[B:].reshape(S, rho, r0.shape[-1]) - r0[sel, None, :]  # (S, rho, 4)
        J[sel] = (dr / torch.diagonal(H, dim1=1, dim2=2)[:, :, None]).transpose(1, 2)
        return r0, J

    def _forward_mode(
        self, W: torch.Tensor, idx: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        B, rho = W.shape
        reps = W.to(dtype=self.dtype, device=self.device).repeat(rho, 1)  # copy k: tangent e_k
        tangents = torch.eye(rho, dtype=self.dtype, device=self.device).repeat_interleave(B, 0)
        goal = self._targets_net[idx.repeat(rho).to(self.device)]
        scale = self._scale

        def residual(w):
            o = self.reacher.outcome(self._latent_net.decode(w), goal)
            return torch.cat([o.hand_pos - goal, o.hand_vel], -1) * scale / MM, o.loss

        with torch.no_grad():
            r, dr, loss = torch.func.jvp(residual, (reps,), (tangents,), has_aux=True)
        self._count(idx, FORWARD_MODE_COST * rho)
        self.calls.append(B * rho)
        cpu = {"device": "cpu", "dtype": torch.float64}
        r, loss = r[:B].to(**cpu), loss[:B].to(**cpu)
        J = dr.reshape(rho, B, -1).permute(1, 2, 0).to(**cpu)
        _check_loss_is_sum_of_squares(loss, r)
        return r, J


def _check_loss_is_sum_of_squares(loss: torch.Tensor, r: torch.Tensor) -> None:
    """The gradient search needs the task's loss to be eq. (32)'s sum of the four squares."""
    ss = 1e-6 * (r**2).sum(-1)
    if not torch.allclose(loss, ss, rtol=1e-3, atol=1e-12):
        j = int(((loss - ss).abs() / ss.clamp_min(1e-30)).argmax())
        raise ValueError(
            f"the task's loss ({float(loss[j]):.4g} m^2) is not the sum of squares of eq. (32)'s "
            f"residuals ({float(ss[j]):.4g} m^2): the gradient search needs a task whose loss is "
            "eq. (32); use --method cmaes for other losses"
        )
