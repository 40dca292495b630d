"""Perturbation in the potent subspace of the initial state: gradient-free learning in fewer trials.

The reach depends on the preparation only through the execution network's initial state
``x = x_e(0)`` (N = 200 numbers per target), and the observability Gramian of the execution
network (eq. 38, ``neuromotor.analysis.gramian``) ranks the directions of ``x`` by how much
they move the muscles. Node perturbation injects ``T x N = 101 x 200`` dimensions of noise per
episode; this learner perturbs ``x`` only along the top ``k`` eigenvectors ``U = [u_1 .. u_k]``
(N, k) of the Gramian, and assigns the credit to the preparation network's weights through the
preparation network alone. The body (execution network and arm) is a black box: only the scalar
loss of each rollout is used (eq. 32, or eq. 32 plus the trajectory costs), never a gradient
through it.

Per update, for each of the n training targets j with prepared state ``x_j`` and probe size
``h_j`` (error-scaled, as node perturbation's noise):

1. Probe (``estimator``):

   - ``"coordinate"``: central differences along each basis vector,
     ``d_ij = [L_j(x_j + h_j u_i) - L_j(x_j - h_j u_i)] / (2 h_j)`` (2 k + 1 rollouts per target
     with the noise-free one), a deterministic estimate of ``U^T dL_j/dx_j``;
   - ``"forward"``: one-sided differences ``[L_j(x_j + h_j u_i) - L_j(x_j)] / h_j`` (k + 1
     rollouts);
   - ``"reward"``: P antithetic pairs along random directions of the subspace,
     ``z_p ~ N(0, I_k)``, ``d_j = mean_p [(L_j(x_j + h_j U z_p) - L_j(x_j - h_j U z_p)) /
     (2 h_j)] z_p`` (2 P + 1 rollouts), unbiased for ``U^T dL_j/dx_j`` to first order in h, as
     node perturbation's estimate is for the whole preparation.

2. Credit: ``g_x,j = U d_j`` is the estimate of the projection ``U U^T dL_j/dx_j``, and
   ``g_W = sum_j (dx_j/dW)^T g_x,j / n`` its image on ``W = (J_p, B_p, b_p)``: one adjoint pass
   through the 101 preparation steps,
   ``lambda_T = g_x``, ``lambda_t = (1 - a) lambda_{t+1} + (1 - r_t^2) (a J_p^T lambda_{t+1})``,
   ``dJ_p = a sum_t lambda_{t+1} r_t^T``, ``dB_p = a (sum_t lambda_{t+1}) u^T``,
   ``db_p = a sum_t lambda_{t+1}``.

3. Step: node perturbation's default ``AdamStep`` on ``g_W`` (error-scaled, with the
   divergence guard).

Bases (``SubspaceConfig.basis``): ``"gramian"`` (eq. 38 at the paper's linearization, computed
once from the execution network's weights), ``"random"`` (k orthonormal directions drawn from
the learner's generator), ``"identity"`` (all N coordinates; needs k = N: full rank, the
perturbation estimate on x_e(0) instead of on the whole preparation).

How local it is. Node perturbation's eqs. (13)-(17) are local: each synapse needs its own
noise, its presynaptic rate and the broadcast reward. Here the probe is a population signal
(k numbers broadcast to the preparation population through ``U``) and the credit assignment is
back-propagation through the preparation network's 101 steps: exact, but neither local in time
nor in space. docs/learning.md sets the equations beside eqs. (12)-(17).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass

import torch
from torch import nn

from ..networks import PREPARATION_STEPS, OneRNN, rate
from ..rollout import Reacher
from ._common import DivergenceGuard, GuardedLearner, learner_inputs
from .node_perturbation import DEFAULT_STEP, AdamStep

__all__ = ["SubspaceConfig", "SubspacePerturbation", "ESTIMATORS", "BASES", "gramian_basis"]

ESTIMATORS = ("coordinate", "forward", "reward")
"""How a target's loss is probed in the subspace: central or one-sided differences along the
basis, or antithetic pairs along random directions of it."""

BASES = ("gramian", "random", "identity")
"""Where the k directions of the subspace come from."""


STEP = dataclasses.replace(DEFAULT_STEP, J_p_lr_factor=0.01)
"""The default step: node perturbation's (``DEFAULT_STEP``: Adam at 1e-2 for ``B_p`` and ``b_p``,
error-scaled, the divergence guard) with ``J_p`` at 0.01 of it instead of 0.1. This learner takes
about seven times as many updates per episode as node perturbation, and Adam moves each noisy
``J_p`` coordinate by about its step at every update, so at 0.1 ``|x_e(0)|`` random-walked from 5
to about 45-60 and the error stalled at 21-79 mm after 60 000 episodes; three times the whole
step did the same (docs/learning.md has both measurements).
"""


def _positive(name: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not (0 < v < math.inf):
        raise ValueError(f"{name} must be a positive finite number, got {v!r}")
    return float(v)


def _count(name: str, v, low: int = 1) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {v!r}")
    return v


@dataclass(frozen=True)
class SubspaceConfig:
    """Hyperparameters of perturbation in the potent subspace of x_e(0).

    Attributes:
        k: dimension of the subspace (1..N).
        basis: ``"gramian"``, ``"random"`` or ``"identity"`` (see the module docstring).
        estimator: ``"coordinate"``, ``"forward"`` or ``"reward"`` (see the module docstring).
        h: probe size along a unit direction of x_e(0) (dimensionless potentials).
        h_reference_mm: the probe of target j is ``h * clip(err_j / h_reference_mm, h_min / h,
            1)`` with ``err_j`` its noise-free error at the previous update, mm (None: fixed).
        h_min: the smallest probe.
        pairs: ``"reward"`` only: antithetic pairs per target per update, P.
        coordinate_below_mm: switch to ``"coordinate"`` once the previous update's mean
            noise-free error is below this, mm (None: never). Near a solution the per-target
            gradients largely cancel in their sum, so the noise of a random-direction estimate no
            longer averages out over the targets while the deterministic differences keep their
            cosine with the exact gradient (``scripts/subspace_learners.py --cosines``).
        step: the Adam step on the estimate (``AdamStep``; node perturbation's default).
    """

    k: int = 16
    basis: str = "gramian"
    estimator: str = "reward"
    h: float = 0.05
    h_reference_mm: float | None = 10.0
    h_min: float = 1e-3
    pairs: int = 4
    coordinate_below_mm: float | None = None
    step: AdamStep = STEP

    def __post_init__(self) -> None:
        _count("k", self.k)
        if self.basis not in BASES:
            raise ValueError(f"basis must be one of {BASES}, got {self.basis!r}")
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"estimator must be one of {ESTIMATORS}, got {self.estimator!r}")
        _positive("h", self.h)
        _positive("h_min", self.h_min)
        if self.h_reference_mm is not None:
            _positive("h_reference_mm", self.h_reference_mm)
        _count("pairs", self.pairs)
        if self.coordinate_below_mm is not None:
            _positive("coordinate_below_mm", self.coordinate_below_mm)
        if not isinstance(self.step, AdamStep):
            raise ValueError(f"step must be an AdamStep(...), got {self.step!r}")

    @classmethod
    def default(cls) -> SubspaceConfig:
        """The tuned configuration (``neuromotor train --method subspace``)."""
        return cls()

    @property
    def probes_per_target(self) -> int:
        """Rollouts per target per update of ``estimator`` (the noise-free one included)."""
        return self.probes_of(self.estimator)

    def probes_of(self, estimator: str) -> int:
        """Rollouts per target per update of ``estimator``."""
        if estimator == "coordinate":
            return 2 * self.k + 1
        if estimator == "forward":
            return self.k + 1
        return 2 * self.pairs + 1


def gramian_basis(exec_net: nn.Module, k: int) -> torch.Tensor:
    """The top ``k`` eigenvectors (N, k) of the execution network's observability Gramian
    (eq. 38 at the paper's linearization, infinite horizon), in the network's dtype."""
    from ..analysis.gramian import execution_system_matrix, observability_gramian

    J, _, V = exec_net._execution_weights()
    Q = observability_gramian(execution_system_matrix(J.detach().cpu(), exec_net.tau_s), V.cpu())
    w, vecs = torch.linalg.eigh(Q)  # ascending
    return vecs[:, torch.argsort(w, descending=True)[:k]].to(J).contiguous()


def _prepare_linear(net: nn.Module, u: torch.Tensor, steps: int):
    """The noise-free preparation's final states (n, N) and the rates r_t (steps, n, N)."""
    J, B, b = net.J_p.detach(), net.B_p.detach(), net.b_p.detach()
    a = net.alpha
    c = a * torch.addmm(b, u, B.T)
    aJT = (a * J.T).contiguous()
    rates = torch.empty((steps, *c.shape), dtype=J.dtype, device=J.device)
    x = torch.zeros_like(c)
    for t in range(steps):
        r = rate(x, out=rates[t])
        x = torch.addmm(torch.add(c, x, alpha=1.0 - a), r, aJT)
    return x, rates


def _vjp(net: nn.Module, u: torch.Tensor, rates: torch.Tensor, lam: torch.Tensor):
    """``(dx(T)/dW)^T lam`` summed over the targets, as (dJ_p, dB_p, db_p)."""
    J = net.J_p.detach()
    a = net.alpha
    aJ = a * J
    steps, n, N = rates.shape
    lams = torch.empty_like(rates)
    for t in range(steps - 1, -1, -1):
        lams[t] = lam
        r = rates[t]
        lam = torch.addcmul(lam * (1.0 - a), lam @ aJ, 1.0 - r * r)
    dJ = a * (lams.reshape(-1, N).T @ rates.reshape(-1, N))
    s = lams.sum(0)
    return dJ, a * (s.T @ u), a * s.sum(0)


class SubspacePerturbation(GuardedLearner):
    """Gradient-free learning of the preparation network by probes of x_e(0) in a subspace.

    Args:
        config: the hyperparameters.
        prep_net: a ``PreparationRNN`` (a ``OneRNN`` shares its weights with the execution
            stage, whose credit a probe of x_e(0) does not assign).
        reacher: the task, the execution network and the arm.
        targets: (n_targets, 2) the training targets, m.
        generator: draws the ``"reward"`` probes and the ``"random"`` basis (CPU; its state is
            part of ``state_dict``).
        preparation_steps: preparation steps (101).
    """

    def __init__(
        self,
        config: SubspaceConfig,
        prep_net: nn.Module,
        reacher: Reacher,
        targets: torch.Tensor,
        generator: torch.Generator,
        preparation_steps: int = PREPARATION_STEPS,
    ) -> None:
        self.targets, self.params = learner_inputs(config, SubspaceConfig, prep_net, targets)
        if isinstance(prep_net, OneRNN):
            raise ValueError(
                "SubspacePerturbation needs the two-network model (network='two-rnn'): a "
                "OneRNN's weights also drive the execution, whose credit a probe of x_e(0) does "
                "not assign"
            )
        c = config
        N = prep_net.n_neurons
        if c.k > N:
            raise ValueError(f"k must be at most N = {N}, got {c.k}")
        if c.basis == "identity" and c.k != N:
            raise ValueError(f'basis "identity" needs k = N = {N}, got k = {c.k}')
        self.config = config
        self.net = prep_net
        self.reacher = reacher
        self.generator = generator
        self.preparation_steps = _count("preparation_steps", preparation_steps)
        ref = prep_net.J_p
        if c.basis == "gramian":
            self.U = gramian_basis(reacher.exec_net, c.k)
        elif c.basis == "random":
            g = torch.randn((N, c.k), generator=generator, dtype=torch.float64)
            self.U = torch.linalg.qr(g)[0].to(ref).contiguous()
        else:
            self.U = torch.eye(N, dtype=ref.dtype, device=ref.device)
        self.last_error_mm: torch.Tensor | None = None
        st = c.step
        self.guard = DivergenceGuard(st.divergence_ratio, st.backoff, st.recovery_updates)
        groups = [
            {"params": [prep_net.J_p], "lr_factor": st.J_p_lr_factor},
            {"params": [prep_net.B_p, prep_net.b_p], "lr_factor": 1.0},
        ]
        self.optimizer = torch.optim.Adam(groups, lr=st.lr, betas=(st.beta1, st.beta2), eps=st.eps)

    @property
    def estimator(self) -> str:
        """The estimator of the next update (``coordinate_below_mm`` may have switched it)."""
        c = self.config
        if (
            c.coordinate_below_mm is not None
            and self.last_error_mm is not None
            and float(self.last_error_mm.mean()) < c.coordinate_below_mm
        ):
            return "coordinate"
        return c.estimator

    @property
    def episodes_per_update(self) -> int:
        """Rollouts of the next update (the noise-free ones included)."""
        return self.targets.shape[0] * self.config.probes_of(self.estimator)

    def probe_sizes(self) -> torch.Tensor:
        """Probe size per target (n_targets,) from the previous update's errors."""
        c = self.config
        n = self.targets.shape[0]
        full = torch.full((n,), c.h, dtype=self.net.J_p.dtype, device=self.targets.device)
        if c.h_reference_mm is None or self.last_error_mm is None:
            return full
        scaled = c.h * self.last_error_mm.to(full) / c.h_reference_mm
        return scaled.clamp(min=min(c.h_min, c.h), max=c.h)

    def _directions(self, n: int) -> torch.Tensor:
        """(n, m, k) probe directions in subspace coordinates: the basis vectors, or z_p."""
        c = self.config
        if self.estimator != "reward":
            return torch.eye(c.k, dtype=self.U.dtype, device=self.U.device).expand(n, -1, -1)
        z = torch.randn((n, c.pairs, c.k), generator=self.generator, dtype=torch.float64)
        return z.to(self.U)

    def probe(self) -> dict:
        """The update's rollouts (no weight change).

        Returns:
            dict with ``u`` (n, M) the inputs, ``z`` (n, m, k) the probe directions in subspace
            coordinates, ``h`` (n,) the probe sizes, ``loss0`` (n,), ``loss_plus`` and
            ``loss_minus`` (n, m) the losses, m^2 (``loss_minus`` None for ``"forward"``), and
            ``error_mm`` (n,) the noise-free errors.
        """
        n = self.targets.shape[0]
        N = self.net.n_neurons
        with torch.no_grad():
            u = self.reacher.task.input(self.targets)
            x = self.net.final_state(u, steps=self.preparation_steps)
            h = self.probe_sizes()
            z = self._directions(n)
            m = z.shape[1]
            step = (h[:, None, None] * z) @ self.U.T  # (n, m, N)
            parts = [x, (x[:, None] + step).reshape(-1, N)]
            if self.estimator != "forward":
                parts.append((x[:, None] - step).reshape(-1, N))
            sides = len(parts) - 1
            tgt = torch.cat([self.targets, self.targets.repeat_interleave(m, 0).repeat(sides, 1)])
            o = self.reacher.outcome(torch.cat(parts), tgt)
            if not torch.isfinite(o.loss).all():
                raise FloatingPointError("non-finite loss in a subspace-perturbation rollout")
        loss = o.loss
        plus = loss[n : n + n * m].view(n, m)
        minus = loss[n + n * m :].view(n, m) if sides == 2 else None
        return {"u": u, "z": z, "h": h, "loss0": loss[:n], "loss_plus": plus,
                "loss_minus": minus, "error_mm": o.error_mm[:n], "episodes": len(tgt),
                "estimator": self.estimator, "mean_loss": float(loss.mean())}  # fmt: skip

    def gradient_estimate(self, p: dict) -> list[torch.Tensor]:
        """The estimate of ``dL/dW`` (the mean loss over the targets, m^2 per unit weight) from a
        ``probe()``, as (J_p, B_p, b_p): through ``U`` and the preparation network only."""
        n = self.targets.shape[0]
        h = p["h"][:, None]
        if p["loss_minus"] is not None:
            dl = (p["loss_plus"] - p["loss_minus"]) / (2.0 * h)  # (n, m)
        else:
            dl = (p["loss_plus"] - p["loss0"][:, None]) / h
        d = (dl[:, :, None] * p["z"]).mean(1) if p["estimator"] == "reward" else dl
        g_x = (d @ self.U.T) / n  # (n, N): U d_j, of the mean over the targets
        _, rates = _prepare_linear(self.net, p["u"], self.preparation_steps)
        return list(_vjp(self.net, p["u"], rates, g_x))

    def step(self, progress: float) -> dict:
        """One update. ``progress`` in [0, 1] is the fraction of the budget spent (schedules).

        Returns:
            dict with ``episodes``, ``loss`` (mean over the update's rollouts, m^2),
            ``noise_free_loss`` and ``noise_free_error_mm`` ((n_targets,), before the update),
            ``sigma`` (the mean probe size), ``step_norm`` and ``reset``.
        """
        p = self.probe()
        err = p["error_mm"]
        info = {
            "episodes": p["episodes"],
            "loss": p["mean_loss"],
            "noise_free_loss": p["loss0"],
            "noise_free_error_mm": err,
            "sigma": float(p["h"].mean()),
        }
        if self.guard.check(err, self.params, self.optimizer):
            self.last_error_mm = self.guard.best["error_mm"].clone()
            return {**info, "step_norm": 0.0, "reset": True}
        self.last_error_mm = err.detach().clone()
        return {**info, "step_norm": self._adam(self.gradient_estimate(p), err, progress),
                "reset": False}  # fmt: skip

    def _adam(self, grads, err: torch.Tensor, progress: float) -> float:
        st = self.config.step
        before = [w.detach().clone() for w in self.params]
        for w, g in zip(self.params, grads, strict=True):
            w.grad = g.clone()
        lr = st.lr if st.lr_final is None else st.lr * (st.lr_final / st.lr) ** progress
        if st.error_reference_mm is not None:  # error-scaled step, as node perturbation's
            lr *= min(max(float(err.mean()) / st.error_reference_mm, st.min_factor), 1.0)
        lr *= self.backoff_scale
        for group in self.optimizer.param_groups:
            group["lr"] = lr * group["lr_factor"]
        self.optimizer.step()
        self.optimizer.zero_grad(set_to_none=True)
        with torch.no_grad():
            sq = [((w - b).double() ** 2).sum() for w, b in zip(self.params, before, strict=True)]
        return float(torch.sqrt(sum(sq)))

    # ------------------------------------------------------------------ checkpoint state
    def state_dict(self) -> dict:
        """Errors, optimizer, generator, basis and guard state (not the weights)."""
        return {
            "last_error_mm": None if self.last_error_mm is None else self.last_error_mm.clone(),
            "optimizer": copy.deepcopy(self.optimizer.state_dict()),
            "generator": self.generator.get_state(),
            "U": self.U.clone(),
            **self.guard.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore ``state_dict()``; raises ValueError if it does not fit this learner."""
        try:
            if tuple(state["U"].shape) != tuple(self.U.shape):
                raise ValueError(
                    f"basis of shape {tuple(state['U'].shape)}, learner has {tuple(self.U.shape)}"
                )
            self.U = state["U"].to(self.U).clone()
            last = state["last_error_mm"]
            self.last_error_mm = None if last is None else last.to(self.targets.device).clone()
            self.optimizer.load_state_dict(state["optimizer"])
            self.generator.set_state(state["generator"])
            self.guard.load_state_dict(state, self.params)
        except (KeyError, TypeError, RuntimeError, AttributeError) as exc:
            msg = f"subspace-perturbation state does not fit this learner: {exc}"
            raise ValueError(msg) from exc
