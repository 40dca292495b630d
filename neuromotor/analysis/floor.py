"""The execution network's floor: the best final error reachable by choosing x_e(0) directly.

The execution network is fixed after initialization and runs without input (eqs. 9-11), so a
reach is a function of its initial state alone, and no learning rule for the preparation network
can do better than the best initial state per target. The floor of an execution network is that
best final hand error, found here by optimizing ``x_e(0)`` (N = 200 numbers per target) through
the differentiable plant under the loss of eq. (32) (``CenterOutTask.loss``: gamma1 = 1,
gamma2 = 0.005 s^2, SI units), all targets in one batch with an independent ``x_e(0)`` each.

Eq. (32) is a sum of squares of four residuals per target,
``rho = (sqrt(gamma1) (p - p_d), sqrt(gamma2) p_dot)`` (m, m), so the default optimizer is
Levenberg-Marquardt (damped Gauss-Newton), with an optional L2 penalty ``lambda ||x_e(0)||^2``
that keeps the initial states moderate (a preparation network has to produce them):

``(J^T J + (lambda + mu s) I) dx = -(J^T rho + lambda x)``, eq. (32) linearized,

with ``J = d rho / d x_e(0)`` (4 x N per target, one backward pass through a batch that holds four
copies of every target), ``s = trace(J^T J) / 4`` and a damping ``mu`` adapted per target (a step
that lowers the penalized loss is accepted and ``mu`` shrinks, otherwise it is rejected and ``mu``
grows). With 4 residuals and N = 200 unknowns the system is solved in its 4 x 4 dual form, so the
step is the damped minimum-norm Gauss-Newton step. ``Adam`` (cosine-decayed step) is available
for comparison. Optimization starts from the network's resting state ``x*`` (its fixed point,
``x* = J_e tanh(x*) + b_e``), where the execution network holds its rest output; extra starts add
Gaussian perturbations, and the best start per target is kept.

The reported numbers come from one final noise-free rollout of the returned initial states, so
they equal ``Reacher.score`` of those states.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch

from ..networks import EXECUTION_STEPS, ExecutionInit, ExecutionRNN, OneRNN
from ..optim import LevenbergMarquardt, levenberg_marquardt
from ..plant.arm import Arm
from ..rollout import Reacher
from ..task import CenterOutTask
from ..units import MM

__all__ = [
    "EXECUTION_INITS",
    "LevenbergMarquardt",
    "Adam",
    "FloorResult",
    "execution_init",
    "resting_state",
    "optimize_initial_states",
    "exec_floor",
    "run_exec_floor",
]

EXECUTION_INITS: dict[str, Callable[[], ExecutionInit]] = {
    "default": ExecutionInit.default,
    "table2": ExecutionInit.table2,
}
"""Named execution-network initializations (the names the CLI accepts)."""

_N_RESIDUALS = 4  # position (2) and scaled velocity (2) per target, eq. (32)


def execution_init(name: str) -> ExecutionInit:
    """The named initialization: ``"default"`` or ``"table2"`` (Table II as written)."""
    if name not in EXECUTION_INITS:
        raise ValueError(f"unknown execution init {name!r}; allowed are {sorted(EXECUTION_INITS)}")
    return EXECUTION_INITS[name]()


def _check_count(name: str, v) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < 1:
        raise ValueError(f"{name} must be a positive integer, got {v!r}")
    return v


def _check_nonnegative(name: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not (0.0 <= v < math.inf):
        raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
    return float(v)


@dataclass(frozen=True)
class Adam:
    """``torch.optim.Adam`` on the penalized loss, step cosine-decayed from ``lr`` to ``lr_final``.

    Attributes:
        iterations: number of steps (one batched rollout and backward pass of ``starts * K``).
        lr: initial step, units of x_e(0).
        lr_final: step at the last iteration.
    """

    iterations: int = 300
    lr: float = 0.02
    lr_final: float = 0.001

    def __post_init__(self) -> None:
        _check_count("iterations", self.iterations)
        if not (0 < self.lr_final <= self.lr < math.inf):
            raise ValueError(
                f"need 0 < lr_final <= lr, got lr={self.lr!r}, lr_final={self.lr_final!r}"
            )

    def step_size(self, it: int) -> float:
        """The step at iteration ``it`` (0-based)."""
        w = 0.5 * (1.0 + math.cos(math.pi * it / max(self.iterations - 1, 1)))
        return self.lr_final + (self.lr - self.lr_final) * w


@dataclass(frozen=True)
class FloorResult:
    """Initial states optimized per target and what they reach.

    Attributes:
        x_e0: (K, N) the best initial state per target.
        final_error_mm: (K,) final distance to the target, mm.
        final_speed_mps: (K,) final hand speed, m/s.
        loss: (K,) eq. (32) without the L2 penalty, m^2.
        sensitivity_mm: (K,) largest singular value of d p_final / d x_e(0) at ``x_e0``: mm of
            final position per unit change of x_e(0) along its most sensitive direction.
        sensitivity_frobenius_mm: (K,) Frobenius norm of the same Jacobian: a perturbation of
            x_e(0) with i.i.d. N(0, eps^2) elements moves the final hand by about
            ``eps * sensitivity_frobenius_mm`` mm (to first order, rms).
        curve: per iteration ``(mean error of the best states so far, mm, mean loss, m^2)``.
        rollouts: episodes simulated in all (the Jacobian copies included).
    """

    x_e0: torch.Tensor
    final_error_mm: torch.Tensor
    final_speed_mps: torch.Tensor
    loss: torch.Tensor
    sensitivity_mm: torch.Tensor
    sensitivity_frobenius_mm: torch.Tensor
    curve: list[tuple[float, float]]
    rollouts: int


def _weights(exec_net) -> tuple[torch.Tensor, torch.Tensor]:
    if isinstance(exec_net, ExecutionRNN):
        return exec_net.J_e, exec_net.b_e
    if isinstance(exec_net, OneRNN):
        return exec_net.J_p, exec_net.b_p
    raise ValueError(f"exec_net must be an ExecutionRNN or a OneRNN, got {type(exec_net).__name__}")


def resting_state(exec_net: ExecutionRNN | OneRNN, iterations: int = 50) -> torch.Tensor:
    """The execution network's fixed point ``x* = J_e tanh(x*) + b_e`` (N,), by Newton from 0.

    Eq. (9) at rest. Falls back to the state after ``EXECUTION_STEPS`` steps of the dynamics
    from 0 when Newton's method does not converge (``|residual| > 1e-6``).
    """
    J_e, b_e = _weights(exec_net)
    J, b = J_e.detach().double().cpu(), b_e.detach().double().cpu()
    eye = torch.eye(J.shape[0], dtype=J.dtype)
    x = torch.zeros_like(b)
    for _ in range(iterations):
        r = torch.tanh(x)
        f = J @ r + b - x
        if float(f.abs().max()) < 1e-12:
            break
        x = x - torch.linalg.solve(J * (1.0 - r**2) - eye, f)
    if not bool(torch.isfinite(x).all()) or float((J @ torch.tanh(x) + b - x).abs().max()) > 1e-6:
        with torch.no_grad():
            x0 = torch.zeros(1, J.shape[0], dtype=J_e.dtype, device=J_e.device)
            return exec_net.execute(x0, EXECUTION_STEPS)[0][-1, 0]
    return x.to(dtype=J_e.dtype, device=J_e.device)


def _residuals(reacher: Reacher, x_e0: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """Residuals of eq. (32), (batch, 4) in mm: loss_m2 = 1e-6 * (rho ** 2).sum(-1)."""
    p, v = reacher.final_hand(x_e0)
    task = reacher.task
    pos = math.sqrt(task.gamma1) * (p - targets)
    vel = math.sqrt(task.gamma2_s2) * v
    return torch.cat([pos, vel], -1) / MM


def _levenberg_marquardt(reacher, targets, x, opt, lam, progress, curve):
    """Returns the best states (B, N), their residuals (B, 4) mm and Jacobians (B, 4, N)."""
    B = x.shape[0]
    targets4 = targets.repeat(_N_RESIDUALS, 1)

    def residuals(x):
        # four copies of every state: copy c carries the gradient of residual c
        xr = x.detach().repeat(_N_RESIDUALS, 1).requires_grad_(True)
        rho = _residuals(reacher, xr, targets4)
        picked = torch.stack([rho[c * B : (c + 1) * B, c] for c in range(_N_RESIDUALS)], -1)
        (grad,) = torch.autograd.grad(picked.sum(), xr)
        Jac = torch.stack([grad[c * B : (c + 1) * B] for c in range(_N_RESIDUALS)], -2)
        return rho[:B].detach(), Jac

    def record(it, best):
        _record(curve, best.residuals, progress, it, reacher.task.gamma1)

    res = levenberg_marquardt(residuals, x, opt, l2_penalty=lam, callback=record)
    return res.x, res.residuals, res.jacobian


def _adam(reacher, targets, x, opt, lam, progress, curve):
    """Returns the best states (B, N) and their residuals (B, 4) mm (no Jacobian)."""
    B = x.shape[0]
    x = x.detach().clone().requires_grad_(True)
    adam = torch.optim.Adam([x], lr=opt.lr)
    best_x = x.detach().clone()
    best_r = None
    best_L = torch.full((B,), math.inf, dtype=x.dtype, device=x.device)
    for it in range(opt.iterations):
        for group in adam.param_groups:
            group["lr"] = opt.step_size(it)
        r = _residuals(reacher, x, targets)
        L = (r**2).sum(-1) + lam * (x**2).sum(-1)
        with torch.no_grad():
            accept = L < best_L
            best_x = torch.where(accept[:, None], x, best_x)
            r = r.detach()
            best_r = r.clone() if best_r is None else torch.where(accept[:, None], r, best_r)
            best_L = torch.where(accept, L, best_L)
        adam.zero_grad()
        L.sum().backward()
        adam.step()
        _record(curve, best_r, progress, it, reacher.task.gamma1)
    return best_x, best_r, None


def _record(curve, best_r, progress, it, gamma1):
    err = best_r[:, :2].norm(dim=-1) / math.sqrt(gamma1)  # mm
    loss = (best_r**2).sum(-1) * MM**2  # eq. (32), m^2
    curve.append((float(err.mean()), float(loss.mean())))
    if progress is not None:
        progress(it, float(err.mean()))


def optimize_initial_states(
    reacher: Reacher,
    targets: torch.Tensor,
    optimizer: LevenbergMarquardt | Adam | None = None,
    *,
    starts: int = 1,
    start_std: float = 0.1,
    l2_penalty_mm2: float = 0.01,
    generator: torch.Generator | None = None,
    progress: Callable[[int, float], None] | None = None,
    initial_states: torch.Tensor | None = None,
) -> FloorResult:
    """Optimize one x_e(0) per target through the reacher's execution network and arm.

    Args:
        reacher: the task, the (fixed) execution network and the arm.
        targets: (K, 2) target positions, m.
        optimizer: ``LevenbergMarquardt()`` (default) or ``Adam()``.
        starts: starts per target; start 0 is the resting state ``x*``, the others add
            i.i.d. N(0, start_std^2) to it; the best per target is kept.
        start_std: spread of the extra starts, units of x_e.
        l2_penalty_mm2: lambda of the penalty ``lambda ||x_e(0)||^2`` added to eq. (32)
            expressed in mm^2, i.e. mm^2 per unit^2 of x_e(0) (0 disables it).
        generator: randomness of the extra starts (needed when ``starts > 1``).
        progress: called as ``progress(iteration, mean_error_mm)`` after every iteration.
        initial_states: (K, N) starting states instead of the resting state (e.g. the learned
            ones, for the floor near a trained network; needs ``starts = 1``).

    Returns:
        FloorResult, its numbers from one final noise-free rollout of the returned states.
    """
    optimizer = LevenbergMarquardt() if optimizer is None else optimizer
    if not isinstance(optimizer, LevenbergMarquardt | Adam):
        raise ValueError(
            f"optimizer must be LevenbergMarquardt() or Adam(), got {type(optimizer).__name__}"
        )
    starts = _check_count("starts", starts)
    start_std = _check_nonnegative("start_std", start_std)
    lam = _check_nonnegative("l2_penalty_mm2", l2_penalty_mm2)
    if not isinstance(reacher, Reacher):
        raise ValueError(f"reacher must be a Reacher, got {type(reacher).__name__}")
    ref = _weights(reacher.exec_net)[0]
    if not torch.is_tensor(targets) or targets.ndim != 2 or targets.shape[1] != 2:
        got = tuple(targets.shape) if torch.is_tensor(targets) else type(targets).__name__
        raise ValueError(f"targets must have shape (K, 2) in m, got {got}")
    targets = targets.to(dtype=ref.dtype, device=ref.device)
    reacher.task.check_reachable(targets.detach().double().cpu())
    K, N = targets.shape[0], reacher.exec_net.n_neurons
    if initial_states is not None:
        if starts != 1:
            raise ValueError(f"initial_states needs starts = 1, got starts = {starts}")
        if not torch.is_tensor(initial_states) or initial_states.shape != (K, N):
            got = getattr(initial_states, "shape", type(initial_states).__name__)
            raise ValueError(f"initial_states must have shape ({K}, {N}), got {got}")
        if not torch.isfinite(initial_states).all():
            raise ValueError("initial_states must be finite")
        x = initial_states.detach().to(ref).expand(1, K, N).clone()
    else:
        x = resting_state(reacher.exec_net).expand(starts, K, N).clone()
    if starts > 1:
        if generator is None:
            raise ValueError("a generator is needed for starts > 1")
        noise = torch.randn(starts - 1, K, N, generator=generator, dtype=torch.float64)
        x[1:] += (start_std * noise).to(x)
    x = x.reshape(starts * K, N)
    targets_b = targets.repeat(starts, 1)
    curve: list[tuple[float, float]] = []
    run = _levenberg_marquardt if isinstance(optimizer, LevenbergMarquardt) else _adam
    best_x, best_r, _ = run(reacher, targets_b, x, optimizer, lam, progress, curve)
    # the best start per target
    L = (best_r**2).sum(-1).reshape(starts, K) + lam * (best_x**2).sum(-1).reshape(starts, K)
    k = L.argmin(0)
    x_best = best_x.reshape(starts, K, N)[k, torch.arange(K)].detach()
    per_episode = (_N_RESIDUALS if run is _levenberg_marquardt else 1) * starts * K
    # final noise-free evaluation, the Jacobian of the final position at the returned states
    xj = x_best.repeat(2, 1).requires_grad_(True)
    p, v = reacher.final_hand(xj)
    Jp = []
    for c in range(2):
        (g,) = torch.autograd.grad(p[c * K : (c + 1) * K, c].sum(), xj, retain_graph=c == 0)
        Jp.append(g[c * K : (c + 1) * K])
    Jp = torch.stack(Jp, -2) / MM  # (K, 2, N), mm per unit
    with torch.no_grad():  # as Reacher.score, plus the speed
        o = reacher.outcome(x_best, targets)
        loss, err, v = o.loss, o.error_mm, o.hand_vel
    return FloorResult(
        x_e0=x_best,
        final_error_mm=err,
        final_speed_mps=v.norm(dim=-1),
        loss=loss,
        sensitivity_mm=torch.linalg.matrix_norm(Jp.double(), ord=2).to(Jp.dtype),
        sensitivity_frobenius_mm=torch.linalg.matrix_norm(Jp, ord="fro"),
        curve=curve,
        rollouts=optimizer.iterations * per_episode + 3 * K,
    )


def exec_floor(
    seed: int,
    init: ExecutionInit | str = "default",
    *,
    optimizer: LevenbergMarquardt | Adam | None = None,
    starts: int = 1,
    start_std: float = 0.1,
    l2_penalty_mm2: float = 0.01,
    dtype: torch.dtype = torch.float32,
    arm: Arm | None = None,
    task: CenterOutTask | None = None,
    targets: torch.Tensor | None = None,
    execution_steps: int = EXECUTION_STEPS,
    progress: Callable[[int, float], None] | None = None,
    device: str | torch.device | None = None,
) -> dict:
    """The floor of the execution network ``ExecutionRNN(init, generator=seed)`` (JSON-ready).

    Args:
        seed: seed of the execution network's initialization (``generator=seed``); the extra
            starts draw from ``torch.Generator().manual_seed(seed)`` too, after the network.
        init: an ``ExecutionInit`` or a name of ``EXECUTION_INITS`` ("default", "table2").
        optimizer: see :func:`optimize_initial_states`.
        starts: see :func:`optimize_initial_states`.
        start_std: see :func:`optimize_initial_states`.
        l2_penalty_mm2: see :func:`optimize_initial_states`.
        progress: see :func:`optimize_initial_states`.
        dtype: dtype of the execution network, hence of the rollouts (float32 by default).
        arm: the plant (``Arm()``, rigid tendons, as ``neuromotor train`` uses by default).
        task: the task (``CenterOutTask(arm.kinematics)`` by default).
        targets: (K, 2) targets, m (``task.targets()``, A-H, by default).
        execution_steps: execution steps (270: t2 = 0.27 s; fewer only for quick checks).
        device: where the plant, the network and the optimization run (None: the CPU; a given
            ``arm`` is moved there). The network is drawn on the CPU and then moved, so a seed
            gives the same network on every device.

    Returns:
        dict with ``seed``, ``init`` (name or "custom"), ``init_params``, ``optimizer``,
        ``target_names``, ``targets_m``, ``final_error_mm`` (per target), ``mean_error_mm``,
        ``max_error_mm``, ``final_speed_mps``, ``loss`` (per target, m^2), ``mean_loss``,
        ``iterations``, ``rollouts``, ``wall_time_s``, ``x0_norm``, ``x0_max_abs``,
        ``rest_state_norm``, ``sensitivity_mm``, ``sensitivity_frobenius_mm``, ``curve``
        (``[iteration, mean_error_mm, mean_loss]``) and ``x0`` (K lists of N floats).
    """
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ValueError(f"seed must be an int, got {seed!r}")
    if isinstance(init, str):
        name, init = init, execution_init(init)
    elif isinstance(init, ExecutionInit):
        name = next((k for k, f in EXECUTION_INITS.items() if f() == init), "custom")
    else:
        raise ValueError(f"init must be an ExecutionInit or a name, got {type(init).__name__}")
    if dtype not in (torch.float32, torch.float64):
        raise ValueError(f"dtype must be torch.float32 or torch.float64, got {dtype!r}")
    optimizer = LevenbergMarquardt() if optimizer is None else optimizer
    device = torch.device("cpu") if device is None else torch.device(device)
    t0 = time.perf_counter()
    arm = (Arm() if arm is None else arm).to(device)
    task = CenterOutTask(arm.kinematics) if task is None else task
    gen = torch.Generator().manual_seed(seed)
    exec_net = ExecutionRNN(init, generator=gen, dtype=dtype).to(device)
    reacher = Reacher(task, exec_net, arm, execution_steps)
    if targets is None:
        targets = task.targets(dtype=dtype, device=device)
        names = list(task.target_names)
    else:
        names = [f"T{i + 1}" for i in range(targets.shape[0])]
        targets = targets.to(device)
    res = optimize_initial_states(
        reacher,
        targets,
        optimizer,
        starts=starts,
        start_std=start_std,
        l2_penalty_mm2=l2_penalty_mm2,
        generator=gen,
        progress=progress,
    )
    wall = time.perf_counter() - t0
    x0 = res.x_e0.double()
    return {
        "seed": seed,
        "init": name,
        "init_params": dataclasses.asdict(init),
        "optimizer": {"name": type(optimizer).__name__, **dataclasses.asdict(optimizer)},
        "starts": starts,
        "start_std": start_std,
        "l2_penalty_mm2": l2_penalty_mm2,
        "dtype": str(dtype).removeprefix("torch."),
        "device": str(device),
        "target_names": names,
        "targets_m": targets.double().tolist(),
        "final_error_mm": res.final_error_mm.double().tolist(),
        "mean_error_mm": float(res.final_error_mm.double().mean()),
        "max_error_mm": float(res.final_error_mm.double().max()),
        "final_speed_mps": res.final_speed_mps.double().tolist(),
        "loss": res.loss.double().tolist(),
        "mean_loss": float(res.loss.double().mean()),
        "iterations": optimizer.iterations,
        "execution_steps": reacher.execution_steps,
        "rollouts": res.rollouts,
        "wall_time_s": wall,
        "x0_norm": x0.norm(dim=-1).tolist(),
        "x0_max_abs": x0.abs().max(-1).values.tolist(),
        "rest_state_norm": float(resting_state(exec_net).double().norm()),
        "sensitivity_mm": res.sensitivity_mm.double().tolist(),
        "sensitivity_frobenius_mm": res.sensitivity_frobenius_mm.double().tolist(),
        "curve": [[i, e, loss] for i, (e, loss) in enumerate(res.curve)],
        "x0": x0.tolist(),
    }


def run_exec_floor(
    seed: int,
    out: str | Path,
    init_name: str = "default",
    iterations: int | None = None,
    starts: int = 1,
    l2_penalty_mm2: float = 0.01,
    execution_steps: int = EXECUTION_STEPS,
    progress: Callable[[int, float], None] | None = None,
    device: str | torch.device | None = None,
) -> dict:
    """``neuromotor exec-floor``: the floor of ``init_name`` with Levenberg-Marquardt, to JSON.

    Args:
        seed: the execution network's seed.
        out: path of the JSON file to write (its folder is created).
        init_name: "default" or "table2".
        iterations: Levenberg-Marquardt iterations (``LevenbergMarquardt().iterations`` if None).
        starts: as for :func:`exec_floor`.
        l2_penalty_mm2: as for :func:`exec_floor`.
        execution_steps: as for :func:`exec_floor`.
        progress: as for :func:`exec_floor`.
        device: as for :func:`exec_floor`.

    Returns:
        the dict written (see :func:`exec_floor`).
    """
    init = execution_init(init_name)
    opt = LevenbergMarquardt() if iterations is None else LevenbergMarquardt(iterations)
    result = exec_floor(
        seed,
        init,
        optimizer=opt,
        starts=starts,
        l2_penalty_mm2=l2_penalty_mm2,
        execution_steps=execution_steps,
        progress=progress,
        device=device,
    )
    result["init"] = init_name
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1) + "\n")
    return result
