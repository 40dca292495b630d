"""The preparation and execution RNNs (paper Section III-A, eqs. 7-12, Tables I-II).

Both networks are leaky rate networks of ``N`` neurons with time constant ``tau`` stepped at
``dt`` (``alpha = dt / tau``):

- ``PreparationRNN`` (learned ``J_p``, ``B_p``, ``b_p``) integrates a constant input ``u`` from
  ``x_p = 0`` for 101 steps, eq. (7)-(8), optionally perturbed by node noise, eq. (12); its final
  potential is the execution network's initial state, ``x_e(0) = x_p(t1)``.
- ``ExecutionRNN`` (fixed buffers ``J_e``, ``b_e``, ``V_e``) evolves autonomously from ``x_e(0)``
  for 270 steps, eq. (9)-(10), and reads out the 9 muscle excitations
  ``z = clip(V_e tanh(x_e), 0, 1)``, eq. (11).
- ``OneRNN`` is the one-network comparison of Sec. IV-A-4: one set of recurrent weights and bias
  used in both stages (``J = J_p = J_e``), the input only during preparation.

Step counting (time-major): ``steps`` preparation updates give ``x_p`` of shape
``(steps + 1, batch, N)``, ``x_p[0] = 0`` and ``x_p[k]`` the potential after ``k`` updates; the
default 101 is the paper's ``(t1 / dt) + 1`` steps over ``[0, t1]`` (eq. 13 sums 101 noise draws),
so noise is ``(steps, batch, N)`` and ``x_e(0) = x_p[-1]``. ``steps`` execution updates (270 for
t2 = 0.27 s) give ``x_e`` ``(steps + 1, batch, N)`` with ``x_e[0] = x_e(0)``, and ``z``
``(steps, batch, 9)`` with ``z[k] = clip(V_e tanh(x_e[k]), 0, 1)``, the excitation the plant
holds over its step ``k`` (zero-order hold).

Where the node noise enters (``noise_in_drive``): eq. (12) adds ``gamma_t ~ N(0, sigma^2)`` to
``x_t`` outside the ``dt / tau`` factor; with the paper's sigma = 6 the stationary noise is
``sigma / sqrt(2 alpha)`` ~ 13 per unit and noisy rollouts are random. By default the noise is
added to the drive, inside the factor,
``x_t = (1 - alpha) x_{t-1} + alpha (J_p r_{t-1} + B_p u + b_p + gamma_t)``, a perturbation of
``alpha gamma_t`` in ``x_t``; ``noise_in_drive=False`` is eq. (12) as written. ``noise_gain`` is
the factor by which ``gamma_t`` enters ``x_t`` (alpha or 1). With the eligibility
``e = sum_t gamma_t r_{t-1}^T`` (eq. 13), to first order in sigma
``E[(R - R0) e] = sigma^2 dR/dJ_p`` for noise in the drive and ``(sigma^2 / alpha) dR/dJ_p``
for eq. (12) as written (likewise for ``B_p``, ``b_p``).

Initialization (Tables I-II): each element of ``B_p, J_p, b_p, J_e, b_e, V_e`` is zero with
probability ``p0``, independently; the others are drawn from ``U(-bound, bound)`` (``B``, ``b``,
``V``) or ``N(0, std^2)`` (``J``). ``J_e`` is then multiplied by one scalar so that its spectral
radius equals ``ExecutionInit.spectral_radius`` (< 1), which keeps the zeros and the shape of the
distribution. All randomness comes from an explicit ``torch.Generator`` or integer seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

__all__ = [
    "rate",
    "PREPARATION_STEPS",
    "EXECUTION_STEPS",
    "PreparationInit",
    "ExecutionInit",
    "PreparationRNN",
    "ExecutionRNN",
    "OneRNN",
    "spectral_radius",
]

PREPARATION_STEPS = 101
"""Preparation updates over [0, t1], t1 = 0.1 s at dt = 1 ms: (t1 / dt) + 1 (paper, Sec. III-A)."""

EXECUTION_STEPS = 270
"""Execution updates (= plant steps) over t2 = 0.27 s at dt = 1 ms."""


def _check_probability(name: str, p: float) -> None:
    if not (0.0 <= p < 1.0):
        raise ValueError(f"{name} must be in [0, 1), got {p!r}")


def _check_positive(name: str, v: float) -> None:
    if not (v > 0.0):
        raise ValueError(f"{name} must be positive, got {v!r}")


@dataclass(frozen=True)
class PreparationInit:
    """Initialization of the preparation network (Table I).

    The field defaults are Table I as written (``table1()``); the library's default is
    ``default()`` (Table I with ``b_p ~ U(-0.1, 0.1)``), which ``PreparationRNN()`` and
    ``OneRNN()`` take when no initialization is given, as training does.

    Attributes:
        p0: probability that an element of ``B_p``, ``J_p`` or ``b_p`` is set to zero.
        B_p_bound: nonzero ``B_p`` elements ~ U(-B_p_bound, B_p_bound).
        b_p_bound: nonzero ``b_p`` elements ~ U(-b_p_bound, b_p_bound).
        J_p_std: nonzero ``J_p`` elements ~ N(0, J_p_std^2).
    """

    p0: float = 0.3
    B_p_bound: float = 0.1
    b_p_bound: float = 0.6
    J_p_std: float = 0.1

    def __post_init__(self) -> None:
        _check_probability("p0", self.p0)
        for name in ("B_p_bound", "b_p_bound", "J_p_std"):
            _check_positive(name, getattr(self, name))

    @classmethod
    def table1(cls) -> PreparationInit:
        """Table I as written: B_p ~ U(-0.1, 0.1), b_p ~ U(-0.6, 0.6), J_p ~ N(0, 0.1^2)."""
        return cls(p0=0.3, B_p_bound=0.1, b_p_bound=0.6, J_p_std=0.1)

    @classmethod
    def default(cls) -> PreparationInit:
        """The initialization used by training by default: Table I with b_p ~ U(-0.1, 0.1).

        A deviation: Table I's bias drives ``x_p(t1)`` to norms of ~10 while the default
        execution network rests at ~0.5, so most excitations start clipped at 0 or 1 (no
        gradient there) and learning stalls for some seeds (docs/learning.md has the numbers).
        """
        return cls(p0=0.3, B_p_bound=0.1, b_p_bound=0.1, J_p_std=0.1)


@dataclass(frozen=True)
class ExecutionInit:
    """Initialization of the execution network (Table II plus the spectral-radius rescaling).

    The field defaults are Table II's draws with the spectral radius rescaled to 0.95
    (``table2()``); the library's default is ``default()`` (self-coupled ``J_e`` and a bias that
    sets the rest point), which ``ExecutionRNN()`` and ``OneRNN()`` take when no initialization
    is given.

    Attributes:
        p0: probability that an element of ``J_e``, ``b_e`` or ``V_e`` is set to zero.
        J_e_std: nonzero ``J_e`` elements ~ N(0, J_e_std^2) before the rescaling.
        spectral_radius: ``J_e`` is multiplied by ``spectral_radius / rho(J_e)`` so that its
            spectral radius is exactly this value; must be in (0, 1) (the paper: "less than 1").
            With N = 200, p0 = 0.3 and std 0.1 the raw radius is about
            ``0.1 sqrt(0.7 * 200) = 1.18`` (circular law), so the rescaling is needed.
        b_e_bound: nonzero ``b_e`` elements ~ U(-b_e_bound, b_e_bound).
        V_e_bound: nonzero ``V_e`` elements ~ U(-V_e_bound, V_e_bound).
        self_coupling: ``a`` in [0, spectral_radius): ``J_e = a I + c W`` with W the sparse
            normal draw and ``c > 0`` chosen so that the spectral radius of J_e is exactly
            ``spectral_radius`` (0: ``J_e = c W``, Table II). Its eigenvalues fill a disk
            around ``a``, all near 1, so every mode of the network is slow (deviation, see
            docs/execution_network.md).
        rest_excitation: None (Table II: b_e drawn as above) or a level in (0, 1): b_e is then
            not drawn but set so that the network rests at a fixed point
            ``x* = atanh(r*)`` whose readout is this excitation for every muscle,
            ``V_e r* = rest_excitation`` with ``r*`` the minimum-norm solution and
            ``b_e = x* - J_e r*`` (eq. 9 at rest). (The U(-b_e_bound, b_e_bound) draw is still
            made, so J_e and V_e are those of the same seed with a drawn bias.)
    """

    p0: float = 0.3
    J_e_std: float = 0.1
    spectral_radius: float = 0.95
    b_e_bound: float = 0.8
    V_e_bound: float = 0.2
    self_coupling: float = 0.0
    rest_excitation: float | None = None

    def __post_init__(self) -> None:
        _check_probability("p0", self.p0)
        for name in ("J_e_std", "b_e_bound", "V_e_bound"):
            _check_positive(name, getattr(self, name))
        if not (0.0 < self.spectral_radius < 1.0):
            raise ValueError(f"spectral_radius must be in (0, 1), got {self.spectral_radius!r}")
        if not (0.0 <= self.self_coupling < self.spectral_radius):
            raise ValueError(
                f"self_coupling must be in [0, spectral_radius = {self.spectral_radius}), "
                f"got {self.self_coupling!r}"
            )
        if self.rest_excitation is not None and not (0.0 < self.rest_excitation < 1.0):
            raise ValueError(
                f"rest_excitation must be None or in (0, 1), got {self.rest_excitation!r}"
            )

    @classmethod
    def table2(cls) -> ExecutionInit:
        """Table II as written: b_e ~ U(-0.8, 0.8), V_e ~ U(-0.2, 0.2), J_e ~ N(0, 0.1^2).

        The paper only says the spectral radius is below 1; here J_e is rescaled to 0.95.
        """
        return cls(p0=0.3, J_e_std=0.1, spectral_radius=0.95, b_e_bound=0.8, V_e_bound=0.2)

    @classmethod
    def default(cls) -> ExecutionInit:
        """The initialization used by default (a deviation from Table II, from the floor study).

        ``J_e = 0.8 I + c W`` (W drawn as Table II, c setting the spectral radius to 0.99) and
        ``b_e`` set so that the network rests where every muscle's excitation is 0.2; p0,
        J_e_std and V_e ~ U(-0.2, 0.2) are Table II's. Table II's network forgets x_e(0) within
        ~100 ms and the best initial states leave tens of mm; this one keeps x_e(0) through the
        reach (slowest modes ~1 s) and its floor is about 0.01 mm mean over A-H
        (docs/execution_network.md).
        """
        return cls(
            p0=0.3,
            J_e_std=0.1,
            spectral_radius=0.99,
            b_e_bound=0.8,
            V_e_bound=0.2,
            self_coupling=0.8,
            rest_excitation=0.2,
        )


# ---------------------------------------------------------------------- sampling helpers
def _as_generator(generator: torch.Generator | int) -> torch.Generator:
    if isinstance(generator, torch.Generator):
        return generator
    if isinstance(generator, int) and not isinstance(generator, bool):
        return torch.Generator().manual_seed(generator)
    raise ValueError(f"generator must be a torch.Generator or an int seed, got {generator!r}")


def _keep_mask(shape, p0: float, gen: torch.Generator) -> torch.Tensor:
    """1 where an element is kept (probability 1 - p0), 0 where it is set to zero."""
    return (torch.rand(shape, generator=gen, dtype=torch.float64) >= p0).to(torch.float64)


def _sparse_uniform(shape, bound: float, p0: float, gen: torch.Generator) -> torch.Tensor:
    values = (2.0 * torch.rand(shape, generator=gen, dtype=torch.float64) - 1.0) * bound
    return values * _keep_mask(shape, p0, gen)


def _sparse_normal(shape, std: float, p0: float, gen: torch.Generator) -> torch.Tensor:
    values = torch.randn(shape, generator=gen, dtype=torch.float64) * std
    return values * _keep_mask(shape, p0, gen)


def spectral_radius(J: torch.Tensor) -> float:
    """Largest eigenvalue modulus of a square matrix (computed in float64)."""
    return float(torch.linalg.eigvals(J.detach().to(torch.float64).cpu()).abs().max())


def _execution_weights(init: ExecutionInit, n: int, d: int, gen: torch.Generator):
    """J_e (n, n) rescaled to init.spectral_radius, b_e (n,), V_e (d, n), and the raw radius."""
    J = _sparse_normal((n, n), init.J_e_std, init.p0, gen)
    b = _sparse_uniform((n,), init.b_e_bound, init.p0, gen)
    V = _sparse_uniform((d, n), init.V_e_bound, init.p0, gen)
    rho = spectral_radius(J)
    if rho == 0.0:
        raise ValueError("J_e drawn with spectral radius 0 (all zero?): cannot rescale it")
    J = _self_coupled(J, init.self_coupling, init.spectral_radius, rho)
    if init.rest_excitation is not None:
        b = _rest_bias(J, V, init.rest_excitation)
    return J, b, V, rho


def _self_coupled(W: torch.Tensor, a: float, radius: float, rho_W: float) -> torch.Tensor:
    """``a I + c W`` with ``c > 0`` such that its spectral radius is ``radius`` (> a)."""
    if a == 0.0:
        return W * (radius / rho_W)
    lam = torch.linalg.eigvals(W)
    lo, hi = 0.0, (radius + a) / rho_W  # |a + c lam| < radius at c = lo, >= radius at c = hi
    for _ in range(200):  # max |a + c lam| is convex in c: bisection on its crossing of radius
        mid = 0.5 * (lo + hi)
        if float((a + mid * lam).abs().max()) < radius:
            lo = mid
        else:
            hi = mid
    return a * torch.eye(W.shape[0], dtype=W.dtype) + lo * W


def _rest_bias(J: torch.Tensor, V: torch.Tensor, level: float) -> torch.Tensor:
    """b_e with the fixed point x* = atanh(r*), V r* = level (all outputs), r* of minimum norm."""
    r = torch.linalg.pinv(V) @ torch.full((V.shape[0],), level, dtype=V.dtype)
    if float(r.abs().max()) >= 1.0:
        raise ValueError(
            f"rest_excitation = {level} needs rates |r*| = {float(r.abs().max()):.3g} >= 1 with "
            f"this V_e: lower rest_excitation or raise V_e_bound"
        )
    return torch.atanh(r) - J @ r  # eq. (9) at rest: x* = J_e tanh(x*) + b_e


def _preparation_weights(init: PreparationInit, n: int, m: int, gen: torch.Generator):
    """B_p (n, m), J_p (n, n), b_p (n,)."""
    B = _sparse_uniform((n, m), init.B_p_bound, init.p0, gen)
    J = _sparse_normal((n, n), init.J_p_std, init.p0, gen)
    b = _sparse_uniform((n,), init.b_p_bound, init.p0, gen)
    return B, J, b


# ---------------------------------------------------------------------- dynamics
_RATE_BY_SIGMOID_MIN = 8192
"""Elements from which ``rate`` computes tanh through the sigmoid (docs/performance.md)."""


def rate(x: torch.Tensor, out: torch.Tensor | None = None) -> torch.Tensor:
    """The firing rate ``r = tanh(x)`` of eqs. (8) and (10).

    On a large batch (at least 8192 elements: 41 samples of 200 neurons) computed as
    ``2 sigmoid(2x) - 1``, the same function to within 2e-7 in float32 (4e-16 in float64) and
    about twice as fast on a CPU, where ``torch.tanh`` costs 3.7 times ``torch.sigmoid``
    (docs/performance.md): the recurrences evaluate it 371 times per episode and the
    node-perturbation eligibility once more per preparation step. On a small batch, where
    each operation costs its overhead, one ``torch.tanh``. Every rate of the networks goes
    through here.
    """
    if x.numel() >= _RATE_BY_SIGMOID_MIN:
        return torch.sub(torch.sigmoid(2.0 * x) * 2.0, 1.0, out=out)
    return torch.tanh(x, out=out)


def _check_tensor(x, name: str, want: tuple, ref: torch.Tensor) -> torch.Tensor:
    """Check that x is a tensor with shape ``want`` (None = any) and ref's dtype and device."""
    shape_txt = "(" + ", ".join("batch" if w is None else str(w) for w in want) + ")"
    if not torch.is_tensor(x):
        raise ValueError(f"{name} must be a tensor of shape {shape_txt}, got {type(x).__name__}")
    if x.ndim != len(want) or any(
        w is not None and s != w for s, w in zip(x.shape, want, strict=True)
    ):
        raise ValueError(f"{name} must have shape {shape_txt}, got {tuple(x.shape)}")
    if x.dtype != ref.dtype or x.device != ref.device:
        raise ValueError(
            f"{name} must have dtype {ref.dtype} on {ref.device} like the network, got "
            f"{x.dtype} on {x.device}"
        )
    return x


def _check_count(name: str, v) -> int:
    if isinstance(v, bool) or not isinstance(v, int | float) or int(v) != v or v < 1:
        raise ValueError(f"{name} must be a positive integer, got {v!r}")
    return int(v)


class _LeakyRNN(nn.Module):
    """Time constants and checks shared by the leaky rate networks."""

    def __init__(self, n_neurons: int, tau_s: float, dt_s: float) -> None:
        super().__init__()
        _check_positive("tau_s", tau_s)
        _check_positive("dt_s", dt_s)
        if dt_s > tau_s:
            raise ValueError(f"dt_s must not exceed tau_s (dt/tau <= 1), got {dt_s} > {tau_s}")
        self.n_neurons = _check_count("n_neurons", n_neurons)
        self.tau_s = float(tau_s)
        self.dt_s = float(dt_s)

    @property
    def alpha(self) -> float:
        """``dt / tau``, the leak factor of eqs. (7) and (9)."""
        return self.dt_s / self.tau_s


class _PreparationStage:
    """Eq. (7)/(12) with the learned ``J_p``, ``B_p``, ``b_p`` of the host module."""

    noise_in_drive: bool

    @property
    def input_dim(self) -> int:
        return self.B_p.shape[1]

    @property
    def noise_gain(self) -> float:
        """Factor by which the node noise gamma_t enters x_t: ``dt / tau`` or 1 (eq. 12)."""
        return self.alpha if self.noise_in_drive else 1.0

    def forward(
        self, u: torch.Tensor, noise: torch.Tensor | None = None, steps: int | None = None
    ) -> torch.Tensor:
        """Preparation trajectory from ``x_p = 0``, eq. (7) (eq. (12) with noise).

        Args:
            u: (batch, M) input, constant over the preparation (the normalized target).
            noise: (steps, batch, N) node noise gamma_t, one draw per update, or None.
            steps: number of updates (101 by default, or noise.shape[0]).

        Returns:
            x_p: (steps + 1, batch, N) potentials, ``x_p[0] = 0``, ``x_p[-1] = x_e(0)``.
        """
        return self._prepare(u, noise, steps, record=True)

    def final_state(
        self, u: torch.Tensor, noise: torch.Tensor | None = None, steps: int | None = None
    ) -> torch.Tensor:
        """``x_p(t1)`` (batch, N), the execution network's initial state (no trajectory kept)."""
        return self._prepare(u, noise, steps, record=False)

    def trajectory_and_rates(
        self, u: torch.Tensor, noise: torch.Tensor | None = None, steps: int | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``forward``'s trajectory x_p (steps + 1, batch, N) and the rates ``r_{t-1} =
        tanh(x_p[t-1])`` (steps, batch, N) the updates used (the node-perturbation eligibility
        needs them; keeping them saves computing them again)."""
        return self._prepare(u, noise, steps, record=True, rates=True)

    def _prepare(self, u, noise, steps, record, rates=False):
        J, B, b = self.J_p, self.B_p, self.b_p
        u = _check_tensor(u, "u", (None, B.shape[1]), J)
        if noise is not None:
            noise = _check_tensor(noise, "noise", (None, u.shape[0], self.n_neurons), J)
            if steps is not None and steps != noise.shape[0]:
                raise ValueError(f"steps={steps!r} does not match noise of {noise.shape[0]} steps")
            steps = noise.shape[0]
        steps = _check_count("steps", PREPARATION_STEPS if steps is None else steps)
        a = self.alpha
        # eq. (7) as x_t = (1 - a) x_{t-1} + (a J_p) r_{t-1} + c_t with c_t = a (B_p u + b_p)
        # (+ a gamma_t inside the factor, or + gamma_t as eq. (12) is written)
        c = a * torch.addmm(b, u, B.T)  # (batch, N)
        g = a if self.noise_in_drive else 1.0
        aJT = (a * J.T).contiguous()
        shape = (u.shape[0], self.n_neurons)
        # without autograd a recorded run writes straight into its output buffers
        into = record and not (torch.is_grad_enabled() and (J.requires_grad or u.requires_grad))
        if into:
            xs = torch.empty((steps + 1, *shape), dtype=J.dtype, device=J.device)
            xs[0].zero_()
            x = xs[0]
        else:
            x = torch.zeros(shape, dtype=J.dtype, device=J.device)
            xs = [x]
        rs = torch.empty((steps, *shape), dtype=J.dtype, device=J.device) if rates and into else []
        for t in range(steps):
            c_t = c if noise is None else torch.add(c, noise[t], alpha=g)
            r = rate(x, out=rs[t]) if rates and into else rate(x)
            if rates and not into:
                rs.append(r)
            x_new = torch.add(c_t, x, alpha=1.0 - a)
            if into:
                x = torch.addmm(x_new, r, aJT, out=xs[t + 1])  # eqs. (7)-(8)
            else:
                x = torch.addmm(x_new, r, aJT)
                if record:
                    xs.append(x)
        if not record:
            return x
        x_p = xs if into else torch.stack(xs)
        if rates:
            return x_p, rs if into else torch.stack(rs)
        return x_p


class _ExecutionStage:
    """Eq. (9)-(11), autonomous, with the weights given by the host's ``_execution_weights``."""

    def _execution_weights(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        raise NotImplementedError

    @property
    def n_outputs(self) -> int:
        return self.V_e.shape[0]

    def readout(self, x_e: torch.Tensor) -> torch.Tensor:
        """Excitations ``clip(V_e tanh(x_e), 0, 1)`` (batch, d) at potentials x_e (batch, N)."""
        J, _, V = self._execution_weights()
        x_e = _check_tensor(x_e, "x_e", (None, self.n_neurons), J)
        return torch.clamp(rate(x_e) @ V.T.contiguous(), 0.0, 1.0)  # eqs. (10)-(11), as execute

    def execute(
        self, x0: torch.Tensor, steps: int = EXECUTION_STEPS
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Autonomous execution from ``x_e(0) = x0``, eqs. (9)-(11).

        Args:
            x0: (batch, N) initial potentials, x_p(t1).
            steps: number of updates (270: t2 = 0.27 s).

        Returns:
            x_e: (steps + 1, batch, N) potentials, ``x_e[0] = x0``.
            z: (steps, batch, d) excitations in [0, 1], ``z[k]`` read out from ``x_e[k]``.
        """
        return self._execute(x0, steps, record=True)

    def excitations(self, x0: torch.Tensor, steps: int = EXECUTION_STEPS) -> torch.Tensor:
        """Only the excitations z (steps, batch, d) of ``execute`` (the potentials not kept)."""
        return self._execute(x0, steps, record=False)[1]

    def _execute(self, x0, steps, record):
        J, b, V = self._execution_weights()
        x = _check_tensor(x0, "x0", (None, self.n_neurons), J)
        steps = _check_count("steps", steps)
        a = self.alpha
        # eq. (9) as (1 - a) x + (a J_e) r + a b_e
        ab, aJT, VT = a * b, (a * J.T).contiguous(), V.T.contiguous()
        xs, zs = [x], []
        for _ in range(steps):
            r = rate(x)  # eq. (10)
            zs.append(torch.clamp(r @ VT, 0.0, 1.0))  # eq. (11), clipped: z_k from x_e[k]
            x = torch.addmm(torch.add(ab, x, alpha=1.0 - a), r, aJT)  # eq. (9)
            if record:
                xs.append(x)
        return (torch.stack(xs) if record else None), torch.stack(zs)


# ---------------------------------------------------------------------- networks
class PreparationRNN(_PreparationStage, _LeakyRNN):
    """The preparation network, eqs. (7), (8) and (12); learned ``J_p``, ``B_p``, ``b_p``.

    ``forward(u, noise, steps)`` gives the trajectory x_p (steps + 1, batch, N),
    ``final_state(u, noise, steps)`` only x_p(t1) (batch, N).

    Args:
        init: initialization distributions (``PreparationInit.default()`` if None, the one
            training uses: Table I with ``b_p ~ U(-0.1, 0.1)``; ``PreparationInit.table1()``
            for Table I as written).
        generator: ``torch.Generator`` or int seed for the initialization.
        n_neurons: N (200).
        input_dim: M, dimension of the input u (2: the normalized target).
        tau_s: time constant, s (10 ms).
        dt_s: time step, s (1 ms).
        noise_in_drive: add the node noise inside the dt/tau factor (True, default) or outside
            as eq. (12) is written (False); see the module docstring.
        dtype: parameter dtype.
    """

    def __init__(
        self,
        init: PreparationInit | None = None,
        *,
        generator: torch.Generator | int,
        n_neurons: int = 200,
        input_dim: int = 2,
        tau_s: float = 0.01,
        dt_s: float = 0.001,
        noise_in_drive: bool = True,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        super().__init__(n_neurons, tau_s, dt_s)
        m = _check_count("input_dim", input_dim)
        self.init = PreparationInit.default() if init is None else init
        self.noise_in_drive = bool(noise_in_drive)
        B, J, b = _preparation_weights(self.init, self.n_neurons, m, _as_generator(generator))
        self.J_p = nn.Parameter(J.to(dtype))
        self.B_p = nn.Parameter(B.to(dtype))
        self.b_p = nn.Parameter(b.to(dtype))


class ExecutionRNN(_ExecutionStage, _LeakyRNN):
    """The execution network, eqs. (9)-(11); ``J_e``, ``b_e``, ``V_e`` fixed buffers.

    ``forward``/``execute(x0, steps)`` give (x_e (steps + 1, batch, N), z (steps, batch, d));
    ``excitations(x0, steps)`` only z; ``readout(x_e)`` the excitations at one state.

    Args:
        init: initialization (``ExecutionInit.default()`` if None; ``ExecutionInit.table2()``
            for Table II as written). The same seed gives the same draws under every init that
            differs only in scales (bounds, std, spectral radius), so such networks differ only
            by those scales.
        generator: ``torch.Generator`` or int seed for the initialization.
        n_neurons: N (200).
        n_outputs: d, the number of muscles (9).
        tau_s: neuron time constant, s (10 ms).
        dt_s: time step, s (1 ms).
        dtype: buffer dtype.

    Attributes:
        raw_spectral_radius: spectral radius of J_e as drawn, before the rescaling.
    """

    def __init__(
        self,
        init: ExecutionInit | None = None,
        *,
        generator: torch.Generator | int,
        n_neurons: int = 200,
        n_outputs: int = 9,
        tau_s: float = 0.01,
        dt_s: float = 0.001,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        super().__init__(n_neurons, tau_s, dt_s)
        d = _check_count("n_outputs", n_outputs)
        self.init = ExecutionInit.default() if init is None else init
        J, b, V, rho = _execution_weights(self.init, self.n_neurons, d, _as_generator(generator))
        self.raw_spectral_radius = rho
        self.register_buffer("J_e", J.to(dtype))
        self.register_buffer("b_e", b.to(dtype))
        self.register_buffer("V_e", V.to(dtype))

    def _execution_weights(self):
        return self.J_e, self.b_e, self.V_e

    def forward(
        self, x0: torch.Tensor, steps: int = EXECUTION_STEPS
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Same as ``execute``."""
        return self.execute(x0, steps)


class OneRNN(_PreparationStage, _ExecutionStage, _LeakyRNN):
    """One network for both stages (Sec. IV-A-4): ``J = J_p = J_e``, one bias, input only in prep.

    Preparation runs eq. (7)/(12) with the input; execution runs eq. (9)-(11) with the same
    ``J_p`` and ``b_p`` and no input, read out by the fixed buffer ``V_e``. The learned
    parameters carry the preparation network's names (``J_p``, ``B_p``, ``b_p``) and the
    preparation stage has the methods of ``PreparationRNN`` (``forward``, ``final_state``,
    ``noise_gain``), so the same learning code perturbs and updates it during preparation only;
    the execution stage has the methods of ``ExecutionRNN`` (``execute``, ``excitations``,
    ``readout``) and takes no noise.

    At initialization ``J_p``, ``b_p``, ``V_e`` are drawn as an execution network (``exec_init``,
    spectral radius rescaled) and ``B_p`` as in Table I (``prep_init``), so that the execution
    stage starts as the same kind of network as the two-RNN execution network.
    ``OneRNN.from_networks`` copies them from an existing pair instead.

    Args:
        prep_init: initialization of ``B_p`` (its ``J_p``/``b_p`` fields are unused;
            ``PreparationInit.default()`` if None, whose ``B_p`` draw is Table I's).
        exec_init: initialization of ``J_p``, ``b_p``, ``V_e`` (``ExecutionInit.default()`` if
            None; ``ExecutionInit.table2()`` for Table II as written).
        generator: as for ``PreparationRNN``.
        n_neurons: as for ``PreparationRNN``.
        input_dim: as for ``PreparationRNN``.
        n_outputs: as for ``ExecutionRNN``.
        tau_s: as for ``PreparationRNN``.
        dt_s: as for ``PreparationRNN``.
        noise_in_drive: as for ``PreparationRNN``.
        dtype: as for ``PreparationRNN``.
    """

    def __init__(
        self,
        prep_init: PreparationInit | None = None,
        exec_init: ExecutionInit | None = None,
        *,
        generator: torch.Generator | int,
        n_neurons: int = 200,
        input_dim: int = 2,
        n_outputs: int = 9,
        tau_s: float = 0.01,
        dt_s: float = 0.001,
        noise_in_drive: bool = True,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        super().__init__(n_neurons, tau_s, dt_s)
        m = _check_count("input_dim", input_dim)
        d = _check_count("n_outputs", n_outputs)
        self.prep_init = PreparationInit.default() if prep_init is None else prep_init
        self.exec_init = ExecutionInit.default() if exec_init is None else exec_init
        self.noise_in_drive = bool(noise_in_drive)
        gen = _as_generator(generator)
        J, b, V, rho = _execution_weights(self.exec_init, self.n_neurons, d, gen)
        pi = self.prep_init
        B = _sparse_uniform((self.n_neurons, m), pi.B_p_bound, pi.p0, gen)
        self.raw_spectral_radius = rho
        self.J_p = nn.Parameter(J.to(dtype))
        self.B_p = nn.Parameter(B.to(dtype))
        self.b_p = nn.Parameter(b.to(dtype))
        self.register_buffer("V_e", V.to(dtype))

    def _execution_weights(self):
        return self.J_p, self.b_p, self.V_e

    @classmethod
    def from_networks(cls, prep: PreparationRNN, execution: ExecutionRNN) -> OneRNN:
        """A one-RNN starting from a two-RNN pair: J, b, V from ``execution``, B from ``prep``."""
        if prep.n_neurons != execution.n_neurons or prep.alpha != execution.alpha:
            raise ValueError(
                f"networks differ: N {prep.n_neurons} vs {execution.n_neurons}, dt/tau "
                f"{prep.alpha} vs {execution.alpha}"
            )
        net = cls(
            prep.init,
            execution.init,
            generator=0,
            n_neurons=prep.n_neurons,
            input_dim=prep.input_dim,
            n_outputs=execution.n_outputs,
            tau_s=prep.tau_s,
            dt_s=prep.dt_s,
            noise_in_drive=prep.noise_in_drive,
            dtype=prep.J_p.dtype,
        )
        with torch.no_grad():
            net.J_p.copy_(execution.J_e)
            net.b_p.copy_(execution.b_e)
            net.B_p.copy_(prep.B_p)
            net.V_e.copy_(execution.V_e)
        net.raw_spectral_radius = execution.raw_spectral_radius
        return net
