"""Node perturbation: reward-modulated learning of the preparation network (Sec. III-B).

One episode is one reach of one target. Each preparation step the potentials get Gaussian noise
``gamma_t ~ N(0, sigma^2)`` per neuron, eq. (12) (by default inside the ``dt / tau`` factor, see
``neuromotor.networks``). The eligibility of an episode is

``e_J = sum_t gamma_t r_{t-1}^T``, ``e_B = sum_t gamma_t u^T``, ``e_b = sum_t gamma_t``

(eqs. 13, 15-17; ``u`` is constant over the preparation), the reward is ``R = -L`` (eq. 32) and
the paper's update is ``dW = eta (R - R0) e`` (eqs. 15-17).

Batching: ``sum_b w_b e_b`` over a batch of episodes with weights ``w_b`` is one matrix product
over the stacked noise and rates, ``einsum('tbi,tbj->ij', gamma * w, r)``: no per-episode
``N x N`` trace is ever formed (``eligibility``).

Baselines ``R0``:

- ``RunningBaseline`` (eq. 14): one running average per target,
  ``R0_k <- alpha_trace R0_k + (1 - alpha_trace) R`` with ``alpha_trace = 0.33`` (Table I). The
  update of an episode uses ``R0_k`` from before the episode (Miconi 2017); using the average
  that already includes ``R`` would multiply every update by ``alpha_trace``, a factor absorbed in
  ``eta``. A target's first episode initializes ``R0_k = R`` and gives no update. In a batch, every
  draw of target k uses the same ``R0_k``, which then absorbs the draws' mean reward.
- ``NoiseFreeBaseline``: ``R0_k`` is the reward of the noise-free reach of target k, run in the
  same batch (8 more rollouts per update). This is the quantity eq. (14) approximates ("the
  expected reward without noise"); it removes the reward's dependence on the current weights from
  ``R - R0`` and doubles as the noise-free evaluation.

Antithetic draws (option): noise comes in pairs ``+gamma, -gamma``; with the noise-free baseline
the pair's ``R - R0`` terms of even order in gamma cancel in the estimate, which matters once the
reach error is comparable to the spread the noise causes.

Error-scaled noise (option ``sigma_reference_mm``): the noise of target k is
``sigma_k = clip(sigma err_k / sigma_reference_mm, sigma_min, sigma)``, ``err_k`` its noise-free
error at the previous update. The hand displacement a noise draw causes is proportional to sigma
(about 9 mm at sigma = 0.1 for a trained network); once it exceeds the error left, the reward
differences are dominated by terms beyond first order and the estimate gets noisy, so a fixed
sigma that explores well early stalls late. Per-episode sigmas keep the estimate unbiased: each
episode's eligibility is divided by its own ``sigma_b^2``. For a task with trajectory costs
(``CenterOutTask.trajectory``) ``err_k`` is the loss-equivalent error ``sqrt(L_k / gamma1)``
(mm) of the noise-free reach instead, and so for the error-scaled step, the draws shared by
error and the divergence guard: there the endpoint error is no longer what is left to learn.

Steps: with the eligibility scaled to the gradient's units,
``g = -mean_b (R_b - R0_b) e_b gain / (sigma_b^2 dt/tau)`` is an estimate of ``dL/dW`` (first
order in sigma; ``gain`` = how gamma enters x_t, ``PreparationRNN.noise_gain``). ``PlainStep``
applies the paper's rule ``dW = eta mean_b (R_b - R0_b) e_b`` (eqs. 15-17); ``AdamStep`` feeds
``g`` to ``torch.optim.Adam``, whose per-parameter normalization makes the step size independent
of the loss scale (the loss falls from ~0.05 m^2 to ~3e-5 m^2 over training, so a fixed ``eta``
that works early is far too small late), and whose momentum averages the estimate's noise over
about ``1 / (1 - beta1)`` updates. ``J_p`` takes a 10x smaller Adam step than ``B_p, b_p`` by
default: with a noisy estimate every Adam coordinate moves by about the step size, and one
recurrent weight acts on all N rates, so equal steps made ``||x_e(0)||`` grow and the error
stall (short runs: 50-70 mm instead of 4-8 mm after ~80k episodes). Either step is optionally
clipped to a maximum norm (over ``J_p, B_p, b_p`` together) so that a rare large reward
fluctuation cannot inflate ``||J_p||``.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass

import torch
from torch import nn

from ..networks import PREPARATION_STEPS, rate
from ..rollout import Reacher
from ._common import PARAMS as _PARAMS
from ._common import DivergenceGuard, GuardedLearner, learner_inputs

__all__ = [
    "RunningBaseline",
    "NoiseFreeBaseline",
    "PlainStep",
    "AdamStep",
    "NodePerturbationConfig",
    "NodePerturbation",
    "Eligibility",
    "eligibility",
    "perturbed_rollout",
]


def _positive(name: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not (v > 0 and math.isfinite(v)):
        raise ValueError(f"{name} must be a positive finite number, got {v!r}")
    return float(v)


def _positive_int(name: str, v) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < 1:
        raise ValueError(f"{name} must be a positive integer, got {v!r}")
    return v


# ---------------------------------------------------------------------- options
@dataclass(frozen=True)
class RunningBaseline:
    """Running-average baseline per target, eq. (14).

    Attributes:
        alpha_trace: filter factor of eq. (14), in [0, 1) (Table I: 0.33).
    """

    alpha_trace: float = 0.33

    def __post_init__(self) -> None:
        if isinstance(self.alpha_trace, bool) or not (0.0 <= self.alpha_trace < 1.0):
            raise ValueError(f"alpha_trace must be in [0, 1), got {self.alpha_trace!r}")


@dataclass(frozen=True)
class NoiseFreeBaseline:
    """``R0`` = reward of the noise-free reach of the same target, in the same batch."""


@dataclass(frozen=True)
class PlainStep:
    """The paper's rule ``dW = eta (R - R0) e`` (eqs. 13, 15-17), averaged over the batch.

    Attributes:
        eta: learning rate at the start (units: 1 / (reward x eligibility); reward in m^2).
        eta_final: learning rate at the end of the budget (geometric schedule), or None for a
            constant eta.
    """

    eta: float = 0.02
    eta_final: float | None = None

    def __post_init__(self) -> None:
        _positive("eta", self.eta)
        if self.eta_final is not None:
            _positive("eta_final", self.eta_final)


@dataclass(frozen=True)
class AdamStep:
    """Adam on the node-perturbation estimate of ``dL/dW`` (see the module docstring).

    Attributes:
        lr: Adam step size at the start (weights are dimensionless).
        lr_final: step size at the end of the budget (geometric schedule), or None (constant).
        beta1, beta2, eps: Adam's moment decay rates and denominator floor.
        J_p_lr_factor: step size of ``J_p`` relative to ``B_p`` and ``b_p`` (Adam moves every
            coordinate by about the step size, and one of the N x N recurrent weights acts on
            all N rates, so a smaller factor keeps the noisy J_p coordinates from dominating).
        error_reference_mm: error-scaled step (needs ``NoiseFreeBaseline``): the step size is
            multiplied by ``clip(err / error_reference_mm, min_factor, 1)``, ``err`` the mean
            noise-free final error of the current update, mm, so that the step shrinks with the
            error as a plain gradient step would (Adam's normalization removes that), without a
            schedule tied to the budget (None: no scaling).
        min_factor: lower bound of the error-scaled factor.
        divergence_ratio: divergence guard (needs ``NoiseFreeBaseline``): when the mean
            noise-free error of an update exceeds ``divergence_ratio`` times the best seen so
            far, the weights go back to the best ones, Adam's moments are reset, that update is
            skipped and the step size is multiplied by ``backoff``; every later update without a
            reset lets the multiplier recover by ``1 / backoff ** (1 / recovery_updates)``, up to
            1. The noise-free errors have no noise, so a rise is a step that overshot, not a
            noisy reading (None: no guard).
        backoff: step-size factor per reset, in (0, 1).
        recovery_updates: updates without a reset that undo one back-off.
    """

    lr: float = 1e-3
    lr_final: float | None = None
    beta1: float = 0.9
    beta2: float = 0.999
    eps: float = 1e-8
    J_p_lr_factor: float = 1.0
    error_reference_mm: float | None = None
    min_factor: float = 0.01
    divergence_ratio: float | None = None
    backoff: float = 0.5
    recovery_updates: int = 50

    def __post_init__(self) -> None:
        _positive("lr", self.lr)
        if self.divergence_ratio is not None and not (
            _positive("divergence_ratio", self.divergence_ratio) > 1
        ):
            raise ValueError(f"divergence_ratio must be > 1 or None, got {self.divergence_ratio!r}")
        if isinstance(self.backoff, bool) or not (0 < self.backoff < 1):
            raise ValueError(f"backoff must be in (0, 1), got {self.backoff!r}")
        _positive_int("recovery_updates", self.recovery_updates)
        if self.error_reference_mm is not None:
            _positive("error_reference_mm", self.error_reference_mm)
        if isinstance(self.min_factor, bool) or not (0 < self.min_factor <= 1):
            raise ValueError(f"min_factor must be in (0, 1], got {self.min_factor!r}")
        _positive("J_p_lr_factor", self.J_p_lr_factor)
        if self.lr_final is not None:
            _positive("lr_final", self.lr_final)
        for name in ("beta1", "beta2"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (0.0 <= v < 1.0):
                raise ValueError(f"{name} must be in [0, 1), got {v!r}")
        _positive("eps", self.eps)


DEFAULT_STEP = AdamStep(
    lr=1e-2, J_p_lr_factor=0.1, error_reference_mm=3.0, min_factor=0.01, divergence_ratio=2.5
)
"""The default step: Adam, 1e-2 for B_p and b_p and 1e-3 for J_p, scaled down with the mean error
below 3 mm; back to the best weights, at half the step, when the error exceeds 2.5 times the
best."""

_BASELINES = (RunningBaseline, NoiseFreeBaseline)
_STEPS = (PlainStep, AdamStep)


@dataclass(frozen=True)
class NodePerturbationConfig:
    """Hyperparameters of node perturbation.

    Attributes:
        sigma: noise standard deviation at the start (default 0.1 with the noise inside the
            dt/tau factor; Table I's 6 is for eq. (12) as written, see ``neuromotor.networks``).
        sigma_final: noise at the end of the budget (geometric schedule), or None (constant).
        baseline: ``NoiseFreeBaseline()`` or ``RunningBaseline(alpha_trace)``.
        step: ``AdamStep(...)`` or ``PlainStep(eta)``.
        noise_draws: K, noisy episodes per target per update (batched mode).
        sequential: the paper's mode: one episode (targets in turn A, B, ...), one update; needs
            ``RunningBaseline`` and ignores ``noise_draws`` and ``antithetic``.
        antithetic: draw noise in ``+gamma, -gamma`` pairs (``noise_draws`` must be even).
        max_step_norm: clip each update of ``(J_p, B_p, b_p)`` to this norm, or None.
        sigma_reference_mm: error-scaled noise (needs ``NoiseFreeBaseline``): the noise of
            target k is ``sigma_k = clip(sigma * err_k / sigma_reference_mm, sigma_min, sigma)``
            with ``err_k`` its noise-free final error (mm) at the previous update, so that the
            hand displacement the noise causes stays proportional to the error left (None:
            the same sigma for every target).
        sigma_min: lower bound of the error-scaled noise.
        draws_by_error: share the ``n_targets * noise_draws`` noisy episodes of an update among
            the targets in proportion to their noise-free errors at the previous update (at
            least one antithetic pair each) instead of equally (needs ``NoiseFreeBaseline`` and
            antithetic draws). The estimate of the summed gradient is a sum of per-target
            means whose variances scale as ``|g_k|^2 / K_k``; with ``|g_k|`` proportional to the
            error (eq. 32 is quadratic), ``K_k`` proportional to the error minimizes the total
            variance for a fixed number of episodes. The estimate stays unbiased (each target's
            mean is divided by its own ``K_k``) and the batch size stays fixed.
        noise_steps: inject the noise only in the last ``noise_steps`` preparation steps (None:
            all of them, the paper's rule). ``1`` is noise at a single time step: ``x_e(0)`` is
            perturbed in N dimensions instead of T x N, and the eligibility keeps only that
            step's term, so the estimate is of the gradient through the last step's drive (a
            truncated gradient, not the whole one; ``single_step()``).
    """

    sigma: float = 0.1
    sigma_final: float | None = None
    baseline: RunningBaseline | NoiseFreeBaseline = NoiseFreeBaseline()
    step: PlainStep | AdamStep = DEFAULT_STEP
    noise_draws: int = 32
    sequential: bool = False
    antithetic: bool = True
    max_step_norm: float | None = None
    sigma_reference_mm: float | None = None
    sigma_min: float = 1e-3
    draws_by_error: bool = False
    noise_steps: int | None = None

    def __post_init__(self) -> None:
        _positive("sigma", self.sigma)
        if self.noise_steps is not None:
            _positive_int("noise_steps", self.noise_steps)
        if not isinstance(self.draws_by_error, bool):
            raise ValueError(f"draws_by_error must be a bool, got {self.draws_by_error!r}")
        if self.draws_by_error and (
            self.sequential
            or not self.antithetic
            or not isinstance(self.baseline, NoiseFreeBaseline)
        ):
            raise ValueError(
                "draws_by_error needs batched antithetic draws with NoiseFreeBaseline (the errors "
                "come from the noise-free rollouts)"
            )
        _positive("sigma_min", self.sigma_min)
        if self.sigma_reference_mm is not None:
            _positive("sigma_reference_mm", self.sigma_reference_mm)
            if not isinstance(self.baseline, NoiseFreeBaseline) or self.sequential:
                raise ValueError(
                    "sigma_reference_mm (error-scaled noise) needs NoiseFreeBaseline in batched "
                    "mode: the errors come from the noise-free rollouts"
                )
        if self.sigma_final is not None:
            _positive("sigma_final", self.sigma_final)
        if not isinstance(self.baseline, _BASELINES):
            raise ValueError(
                f"baseline must be NoiseFreeBaseline() or RunningBaseline(...), got "
                f"{self.baseline!r}"
            )
        if not isinstance(self.step, _STEPS):
            raise ValueError(f"step must be AdamStep(...) or PlainStep(...), got {self.step!r}")
        _positive_int("noise_draws", self.noise_draws)
        if not isinstance(self.sequential, bool) or not isinstance(self.antithetic, bool):
            raise ValueError("sequential and antithetic must be booleans")
        if self.sequential and not isinstance(self.baseline, RunningBaseline):
            raise ValueError(
                "sequential mode (one episode, one update) needs RunningBaseline: the noise-free "
                "baseline is a second rollout per episode"
            )
        if isinstance(self.step, AdamStep) and (
            self.step.error_reference_mm is not None or self.step.divergence_ratio is not None
        ):
            if not isinstance(self.baseline, NoiseFreeBaseline) or self.sequential:
                raise ValueError(
                    "AdamStep(error_reference_mm=... or divergence_ratio=...) needs "
                    "NoiseFreeBaseline in batched mode: the errors come from the noise-free "
                    "rollouts"
                )
        if self.antithetic and not self.sequential and self.noise_draws % 2:
            raise ValueError(f"antithetic draws need an even noise_draws, got {self.noise_draws}")
        if self.max_step_norm is not None:
            _positive("max_step_norm", self.max_step_norm)

    @classmethod
    def default(cls) -> NodePerturbationConfig:
        """The tuned batched rule (the default of ``neuromotor train``).

        8 targets x 64 antithetic draws (shared among the targets in proportion to their errors)
        + 8 noise-free baseline rollouts per update (520 episodes), sigma = 0.1 inside dt/tau
        scaled down with each target's error (``sigma_reference_mm = 10``), Adam at 1e-2 for
        ``B_p, b_p`` and 1e-3 for ``J_p`` scaled down with the mean error below 3 mm, with the
        divergence guard at 2.5 times the best error (``DEFAULT_STEP``). docs/learning.md gives
        the measurements behind each choice.
        """
        return cls(
            sigma=0.1,
            baseline=NoiseFreeBaseline(),
            step=DEFAULT_STEP,
            noise_draws=64,
            antithetic=True,
            sigma_reference_mm=10.0,
            sigma_min=1e-3,
            draws_by_error=True,
        )

    @classmethod
    def single_step(cls, sigma: float = 0.3) -> NodePerturbationConfig:
        """``default()`` with the noise at the last preparation step only (``noise_steps=1``).

        One step of noise inside the dt/tau factor moves x_e(0) by ``a sigma`` per neuron,
        against about ``sqrt(a / 2) sigma`` for noise at all 101 steps, hence the larger sigma.
        """
        return dataclasses.replace(cls.default(), sigma=sigma, noise_steps=1)

    @classmethod
    def paper(cls, eta: float = 0.02, sigma: float = 1.0) -> NodePerturbationConfig:
        """The paper's rule: one episode (targets in turn), one plain update, eq. (14) baseline."""
        return cls(
            sigma=sigma,
            baseline=RunningBaseline(0.33),
            step=PlainStep(eta=eta),
            sequential=True,
            antithetic=False,
        )

    def sigma_at(self, progress: float) -> float:
        """Noise std at ``progress`` in [0, 1] of the budget (geometric interpolation)."""
        return _geometric(self.sigma, self.sigma_final, progress)


def _geometric(start: float, final: float | None, progress: float) -> float:
    if final is None:
        return start
    p = min(max(float(progress), 0.0), 1.0)
    return start * (final / start) ** p


# ---------------------------------------------------------------------- the estimate
@dataclass(frozen=True)
class Eligibility:
    """Weighted sums of eligibilities over a batch: ``sum_b w_b e_b`` (eqs. 13, 15-17).

    Attributes:
        J_p: (N, N) ``sum_b w_b sum_t gamma_t r_{t-1}^T``.
        B_p: (N, M) ``sum_b w_b sum_t gamma_t u^T``.
        b_p: (N,) ``sum_b w_b sum_t gamma_t``.
    """

    J_p: torch.Tensor
    B_p: torch.Tensor
    b_p: torch.Tensor

    def as_dict(self) -> dict[str, torch.Tensor]:
        return {"J_p": self.J_p, "B_p": self.B_p, "b_p": self.b_p}


def eligibility(
    noise: torch.Tensor,
    x_p: torch.Tensor,
    u: torch.Tensor,
    weights: torch.Tensor,
    r_prev: torch.Tensor | None = None,
) -> Eligibility:
    """``sum_b w_b e_b`` for a batch of episodes, each sum one matrix product.

    Args:
        noise: (T, batch, N) node noise gamma_t, t = 1..T.
        x_p: (T + 1, batch, N) preparation potentials, ``x_p[0] = 0`` (``PreparationRNN.forward``).
        u: (batch, M) preparation inputs (constant over the preparation).
        weights: (batch,) per-episode weights w_b, e.g. ``(R_b - R0_b) / batch``.
        r_prev: (T, batch, N) the rates ``tanh(x_p[:-1])``, if the caller kept them
            (``PreparationRNN.trajectory_and_rates``); computed from x_p otherwise.

    Returns:
        ``Eligibility`` of shapes (N, N), (N, M), (N,).
    """
    T, B, N = noise.shape
    if x_p.shape != (T + 1, B, N):
        raise ValueError(f"x_p must have shape {(T + 1, B, N)} for noise {tuple(noise.shape)}")
    if u.ndim != 2 or u.shape[0] != B or weights.shape != (B,):
        raise ValueError(
            f"u must be ({B}, M) and weights ({B},), got {tuple(u.shape)}, {tuple(weights.shape)}"
        )
    if r_prev is None:
        r_prev = rate(x_p[:-1])  # r_{t-1}, eq. (8)
    elif r_prev.shape != (T, B, N):
        raise ValueError(f"r_prev must have shape {(T, B, N)}, got {tuple(r_prev.shape)}")
    wg = noise * weights[None, :, None]
    # eq. (15) as one (N, T B) x (T B, N) product (a plain mm: einsum was 4x slower here)
    e_J = wg.reshape(T * B, N).T @ r_prev.reshape(T * B, N)
    g_sum = wg.sum(0)  # (B, N): w_b sum_t gamma_t
    return Eligibility(J_p=e_J, B_p=g_sum.T @ u, b_p=g_sum.sum(0))  # eqs. (16), (17)


def perturbed_rollout(
    reacher: Reacher, prep_net: nn.Module, targets: torch.Tensor, noise: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Noisy preparation, then the reach; no gradients.

    Args:
        reacher: task + execution network + arm.
        prep_net: a ``PreparationRNN`` or ``OneRNN`` (perturbed during preparation only).
        targets: (batch, 2) targets, m.
        noise: (T, batch, N) node noise (zeros give the noise-free reach exactly).

    Returns:
        loss: (batch,) eq. (32), m^2; x_p: (T + 1, batch, N) potentials; u: (batch, M) inputs;
        error_mm: (batch,) final distance to the targets, mm.
    """
    return _perturbed_rollout(reacher, prep_net, targets, noise)[:4]


def _perturbed_rollout(reacher, prep_net, targets, noise):
    """`perturbed_rollout`, and the preparation's rates r_{t-1} (T, batch, N) as a fifth."""
    with torch.no_grad():
        u = reacher.task.input(targets)
        x_p, r_prev = prep_net.trajectory_and_rates(u, noise)
        outcome = reacher.outcome(x_p[-1], targets)
        loss, error_mm = outcome.loss, outcome.error_mm
    return loss, x_p, u, error_mm, r_prev


# ---------------------------------------------------------------------- the learner
class NodePerturbation(GuardedLearner):
    """The node-perturbation learner: noise, rollouts, baseline and updates of ``prep_net``.

    All randomness comes from ``generator`` (its state is part of ``state_dict``).

    Args:
        config: the hyperparameters.
        prep_net: ``PreparationRNN`` or ``OneRNN``; its ``J_p``, ``B_p``, ``b_p`` are updated.
        reacher: the task, the execution network (``prep_net`` itself for a ``OneRNN``) and the arm.
        targets: (n_targets, 2) the training targets, m (A-H).
        generator: the noise generator (CPU).
        preparation_steps: preparation updates per episode (101: t1 = 0.1 s).
    """

    def __init__(
        self,
        config: NodePerturbationConfig,
        prep_net: nn.Module,
        reacher: Reacher,
        targets: torch.Tensor,
        generator: torch.Generator,
        preparation_steps: int = PREPARATION_STEPS,
    ) -> None:
        self.targets, self.params = learner_inputs(
            config, NodePerturbationConfig, prep_net, targets
        )
        self.config = config
        self.net = prep_net
        self.reacher = reacher
        self.generator = generator
        self.preparation_steps = _positive_int("preparation_steps", preparation_steps)
        n = targets.shape[0]
        ref = prep_net.J_p
        self.device = ref.device  # bookkeeping lives with the weights; noise is drawn on the CPU
        self.R0 = torch.zeros(n, dtype=ref.dtype, device=ref.device)  # RunningBaseline, eq. (14)
        self.R0_set = torch.zeros(n, dtype=torch.bool, device=ref.device)
        self.next_target = 0  # sequential mode: targets in turn
        self.last_error_mm: torch.Tensor | None = None  # noise-free errors, previous update
        self.optimizer = None
        step = config.step
        self.guard = (  # only the Adam step has a guard; the others read ratio None
            DivergenceGuard(step.divergence_ratio, step.backoff, step.recovery_updates)
            if isinstance(step, AdamStep)
            else DivergenceGuard(None, 0.5, 1)
        )
        if isinstance(config.step, AdamStep):
            s = config.step
            groups = [
                {"params": [prep_net.J_p], "lr_factor": s.J_p_lr_factor},
                {"params": [prep_net.B_p, prep_net.b_p], "lr_factor": 1.0},
            ]
            self.optimizer = torch.optim.Adam(groups, lr=s.lr, betas=(s.beta1, s.beta2), eps=s.eps)

    @property
    def episodes_per_update(self) -> int:
        """Rollouts per update (noise-free baseline rollouts included)."""
        c = self.config
        if c.sequential:
            return 1
        n = self.targets.shape[0]
        return n * c.noise_draws + (n if isinstance(c.baseline, NoiseFreeBaseline) else 0)

    def _draw(self, T: int, sigma: torch.Tensor, out: torch.Tensor | None = None) -> torch.Tensor:
        """Noise (T, B, N) with std sigma[b] (B,) for episode b (written into ``out`` if given)."""
        ref = self.net.J_p
        shape = (T, sigma.shape[0], self.net.n_neurons)
        g = torch.randn(shape, generator=self.generator, dtype=ref.dtype)  # CPU: same draws on
        return torch.mul(g.to(ref.device), sigma[None, :, None], out=out)  # every device

    def target_sigmas(self, progress: float) -> torch.Tensor:
        """Noise std per target (n_targets,) at ``progress`` (see ``sigma_reference_mm``)."""
        c = self.config
        sigma = c.sigma_at(progress)
        n = self.targets.shape[0]
        full = torch.full((n,), sigma, dtype=self.net.J_p.dtype, device=self.device)
        if c.sigma_reference_mm is None or self.last_error_mm is None:
            return full
        scaled = sigma * self.last_error_mm.to(full) / c.sigma_reference_mm
        return scaled.clamp(min=min(c.sigma_min, sigma), max=sigma)

    def step(self, progress: float) -> dict:
        """One update. ``progress`` in [0, 1] is the fraction of the budget spent (schedules).

        Returns:
            dict with ``episodes`` (rollouts used), ``loss`` (mean loss of the noisy episodes,
            m^2), ``noise_free_loss`` and ``noise_free_error_mm`` ((n_targets,) tensors before
            the update, from the noise-free baseline rollouts; None with a running baseline),
            ``sigma``, ``step_norm``.
        """
        e, info = self._batch(progress, gradient=not isinstance(self.config.step, PlainStep))
        err = info.get("control_error_mm", info["noise_free_error_mm"])
        if self._diverged(err):
            info["step_norm"] = 0.0  # back to the best weights; this batch's estimate is stale
            info["reset"] = True
            return info
        info["step_norm"] = self._apply(e, progress, err)
        info["reset"] = False
        if err is not None:
            self.last_error_mm = err.detach().clone()
        return info

    def estimate(self, progress: float = 0.0) -> tuple[Eligibility, dict]:
        """The node-perturbation estimate of ``dL/dW`` from one batch, weights left unchanged.

        Draws the batch's noise from the learner's generator (and, with a running baseline,
        updates it) exactly as ``step`` would; useful to compare the estimate with the exact
        gradient (``torch.autograd`` through ``reacher.loss_from_inputs``).

        Returns:
            ``Eligibility`` holding the estimates of ``dL/dJ_p``, ``dL/dB_p``, ``dL/db_p`` (the
            mean loss over the batch's noisy episodes' targets, m^2 per unit weight), and the
            info dict of ``step`` without ``step_norm``.
        """
        return self._batch(progress, gradient=True)

    def draw_counts(self) -> torch.Tensor | None:
        """Noisy episodes per target for the next update (``draws_by_error``), else None.

        ``n_targets * noise_draws / 2`` antithetic pairs shared in proportion to the previous
        update's noise-free errors, at least one pair per target (largest remainders).
        """
        c = self.config
        if not c.draws_by_error or self.last_error_mm is None:
            return None
        n = self.targets.shape[0]
        pairs = n * c.noise_draws // 2
        err = self.last_error_mm.detach().double().cpu().clamp_min(0)
        share = err / err.sum() if float(err.sum()) > 0 else torch.full((n,), 1.0 / n)
        extra = share * (pairs - n)  # one pair each, the rest by error
        k = extra.floor()
        left = int(pairs - n - k.sum())
        k[torch.argsort(extra - k, descending=True, stable=True)[:left]] += 1
        return (2 * (k + 1)).long().to(self.device)

    def _batch(self, progress: float, gradient: bool) -> tuple[Eligibility, dict]:
        """Noise, the batched rollouts, the baseline and the weighted eligibility sum.

        ``gradient``: weights ``w_b`` such that ``sum_b w_b e_b`` estimates ``dL/dW``
        (``-(R_b - R0_b) gain / (B sigma_b^2)``); otherwise the paper's ``(R_b - R0_b) / B``.
        """
        c = self.config
        sig_k = self.target_sigmas(progress)
        n = self.targets.shape[0]
        T = self.preparation_steps
        if c.sequential:
            idx = torch.tensor([self.next_target], device=self.device)
            self.next_target = (self.next_target + 1) % n
            noise = self._draw(T, sig_k[idx])
            n_noisy = 1
        else:
            K = c.noise_draws
            per_target = self.draw_counts()
            if per_target is None:
                idx = torch.arange(n, device=self.device).repeat(K)  # draw-major: b = k n + target
            else:  # pairs per target: the first halves, then their antithetic partners
                half_idx = torch.repeat_interleave(
                    torch.arange(n, device=self.device), per_target // 2
                )
                idx = torch.cat([half_idx, half_idx])
            n_noisy = n * K
            free = isinstance(c.baseline, NoiseFreeBaseline)
            # one buffer: the noisy episodes, then zeros for the noise-free baseline rollouts
            noise = torch.empty(
                T, n_noisy + (n if free else 0), self.net.n_neurons, dtype=self.net.J_p.dtype,
                device=self.device,
            )  # fmt: skip
            if c.antithetic:
                h = n_noisy // 2
                self._draw(T, sig_k[idx[:h]], out=noise[:, :h])
                torch.neg(noise[:, :h], out=noise[:, h:n_noisy])  # pair b, b + nK/2: same target
            else:
                self._draw(T, sig_k[idx], out=noise[:, :n_noisy])
            if free:
                idx = torch.cat([idx, torch.arange(n, device=self.device)])
                noise[:, n_noisy:].zero_()
        if c.noise_steps is not None and c.noise_steps < T:
            noise[: T - c.noise_steps].zero_()  # noise in the last noise_steps steps only
        targets = self.targets[idx]
        loss, x_p, u, error_mm, r_prev = _perturbed_rollout(self.reacher, self.net, targets, noise)
        if not torch.isfinite(loss).all():
            raise FloatingPointError("non-finite loss in a node-perturbation rollout")
        R = -loss  # eq. (32): L = -R
        noise_free = noise_free_mm = None
        if isinstance(c.baseline, NoiseFreeBaseline):
            noise_free, noise_free_mm = loss[n_noisy:], error_mm[n_noisy:]
            R0 = -noise_free[idx[:n_noisy]]
            valid = torch.ones(n_noisy, dtype=torch.bool, device=self.device)
        else:
            tgt = idx[:n_noisy]
            R0, valid = self.R0[tgt].clone(), self.R0_set[tgt].clone()
            self._update_running(tgt, R[:n_noisy].detach())
        adv = torch.where(valid, R[:n_noisy] - R0, torch.zeros_like(R0))  # R - R0, eq. (13)
        w = torch.zeros_like(R)
        if not gradient:
            w[:n_noisy] = adv / n_noisy  # the paper's mean_b (R_b - R0_b) e_b, eqs. (15)-(17)
        else:  # -w_b e_b sums to the estimate of dL/dW: E[(R - R0) e] = sigma_b^2 ... dR/dW
            gain = self.net.noise_gain / self.net.alpha
            tgt = idx[:n_noisy]
            if c.sequential:  # one episode of one target estimates the mean over targets
                w[:n_noisy] = -adv * gain / (n_noisy * sig_k[tgt] ** 2)
            else:  # the sum over targets of each target's mean over its K_k draws, over n
                draws = torch.bincount(tgt, minlength=n).to(adv)[tgt]
                w[:n_noisy] = -adv * gain / (n * draws * sig_k[tgt] ** 2)
        e = eligibility(noise, x_p, u, w, r_prev)
        info = {
            "episodes": len(idx),
            "loss": float(loss[:n_noisy].mean()),
            "noise_free_loss": noise_free,
            "noise_free_error_mm": noise_free_mm,
            "sigma": float(sig_k.mean()),
        }
        if noise_free is not None and self.reacher.task.trajectory is not None:
            info["control_error_mm"] = _loss_error_mm(noise_free, self.reacher.task.gamma1)
        return e, info

    def _update_running(self, tgt: torch.Tensor, R: torch.Tensor) -> None:
        a = self.config.baseline.alpha_trace
        sums = torch.zeros_like(self.R0).index_add_(0, tgt, R)
        counts = torch.zeros_like(self.R0).index_add_(0, tgt, torch.ones_like(R))
        seen = counts > 0
        mean = sums / counts.clamp(min=1)
        new = torch.where(self.R0_set, a * self.R0 + (1 - a) * mean, mean)  # eq. (14)
        self.R0 = torch.where(seen, new, self.R0)
        self.R0_set = self.R0_set | seen

    def _apply(self, e: Eligibility, progress: float, error_mm: torch.Tensor | None) -> float:
        c = self.config
        ed = e.as_dict()
        with torch.no_grad():
            if isinstance(c.step, PlainStep):
                eta = _geometric(c.step.eta, c.step.eta_final, progress)
                deltas = [eta * ed[name] for name in _PARAMS]  # eqs. (15)-(17)
                norm = _norm(deltas)
                scale = _clip_scale(norm, c.max_step_norm)
                for p, d in zip(self.params, deltas, strict=True):
                    p.add_(d, alpha=scale)
                return norm * scale
            # Adam on g = -mean_b (R_b - R0_b) e_b gain / (sigma_b^2 dt/tau), estimating dL/dW
            before = [p.detach().clone() for p in self.params]
            for p, name in zip(self.params, _PARAMS, strict=True):
                p.grad = ed[name].clone()
            lr = _geometric(c.step.lr, c.step.lr_final, progress)
            if c.step.error_reference_mm is not None:  # error-scaled step
                ratio = float(error_mm.mean()) / c.step.error_reference_mm
                lr *= min(max(ratio, c.step.min_factor), 1.0)
            lr *= self.backoff_scale
            for group in self.optimizer.param_groups:
                group["lr"] = lr * group["lr_factor"]
            self.optimizer.step()
            self.optimizer.zero_grad(set_to_none=True)
            deltas = [p - b for p, b in zip(self.params, before, strict=True)]
            norm = _norm(deltas)
            scale = _clip_scale(norm, c.max_step_norm)
            if scale < 1.0:
                for p, b, d in zip(self.params, before, deltas, strict=True):
                    p.copy_(b + scale * d)
            return norm * scale

    def _diverged(self, error_mm: torch.Tensor | None) -> bool:
        """Divergence guard (``AdamStep.divergence_ratio``, ``learning._common.DivergenceGuard``).

        Returns True when the weights were reset (the update is then skipped).
        """
        if self.guard.check(error_mm, self.params, self.optimizer):
            self.last_error_mm = self.guard.best["error_mm"].clone()
            return True
        return False

    # ------------------------------------------------------------------ checkpoint state
    def state_dict(self) -> dict:
        """Baseline, optimizer, target counter and generator state (not the weights)."""
        return {
            "R0": self.R0.clone(),
            "R0_set": self.R0_set.clone(),
            "next_target": self.next_target,
            "last_error_mm": None if self.last_error_mm is None else self.last_error_mm.clone(),
            "optimizer": None
            if self.optimizer is None
            else copy.deepcopy(self.optimizer.state_dict()),
            "generator": self.generator.get_state(),
            **self.guard.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore ``state_dict()``; raises ValueError if it does not fit this learner."""
        try:
            R0, R0_set = state["R0"], state["R0_set"]
            if R0.shape != self.R0.shape or R0_set.shape != self.R0_set.shape:
                raise ValueError(
                    f"baseline state for {tuple(R0.shape)} targets, learner has "
                    f"{tuple(self.R0.shape)}"
                )
            if (state["optimizer"] is None) != (self.optimizer is None):
                raise ValueError("optimizer state does not match the step rule")
            self.R0 = R0.to(self.R0).clone()
            self.R0_set = R0_set.to(device=self.device, dtype=torch.bool).clone()
            self.next_target = int(state["next_target"])
            last = state["last_error_mm"]
            self.last_error_mm = None if last is None else last.to(self.device).clone()
            if self.optimizer is not None:
                self.optimizer.load_state_dict(state["optimizer"])
            self.generator.set_state(state["generator"])
            self.guard.load_state_dict(state, self.params)
        except (KeyError, TypeError, RuntimeError, AttributeError) as exc:
            raise ValueError(f"node-perturbation state does not fit this learner: {exc}") from exc


def _loss_error_mm(loss: torch.Tensor, gamma1: float) -> torch.Tensor:
    """``sqrt(L / gamma1)`` in mm: the error that a task's loss L (m^2) is worth.

    With trajectory costs the endpoint error no longer measures what is left to learn, so the
    error-scaled noise, the error-scaled step, the draws shared by error and the divergence guard
    follow this loss-equivalent error instead (for eq. (32) alone it is the endpoint error with
    the final speed folded in, and the endpoint error is kept).
    """
    return torch.sqrt(loss.clamp_min(0) / gamma1) / 1e-3


def _norm(tensors) -> float:
    return float(torch.sqrt(sum((t.double() ** 2).sum() for t in tensors)))


def _clip_scale(norm: float, max_norm: float | None) -> float:
    if max_norm is None or norm <= max_norm or norm == 0.0:
        return 1.0
    return max_norm / norm
