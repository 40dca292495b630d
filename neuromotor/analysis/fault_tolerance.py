"""Fault tolerance of learned initial states along the Gramian eigenvectors (Sec. IV-C, Fig. 12).

``fault_tolerance(checkpoint_dir, out_dir, ...)`` loads a trained run, linearizes its execution
network (``A = 0.8 J_e - I``, eq. 34), computes the observability Gramian ``Q`` of
``(A / tau, V_e)`` (eq. 38, `observability_gramian`; infinite horizon unless ``horizon_s``),
sorts its N = 200 eigenvectors by descending eigenvalue into 25 sets of 8
(`eigen_direction_sets`), and adds noise of fixed Euclidean norms along each eigenvector to the
noise-free learned initial states of the circle's targets (`noise_along_directions`). The
deviation of one perturbed reach is the distance between its final hand position and that of the
unperturbed reach from the same state, mm; ``deviation_mm[norm][set]`` is its mean over the set's
8 eigenvectors, both signs and the targets.

Gramians. ``gramian="linearized"`` (default) is the paper's: the Lyapunov Gramian of the network
linearized with one tanh slope for every neuron (eqs. 34-38). ``gramian="trajectory"`` is the
empirical Gramian of the network linearized along the learned reaches themselves
(`trajectory_gramian`: exact tanh slopes and clipping, the execution horizon t2 unless
``horizon_s``); it ranks directions by how much they really change the excitations from the
learned states. docs/experiments/fault_tolerance.md compares the two.

Signs. An eigenvector is defined up to its sign, so each direction is applied with both signs
(``+r e`` and ``-r e``) and the two deviations are averaged (``signs="both"``, the default);
``signs="positive"`` uses ``+r e`` only (half the rollouts).

Noise norms. The default norms (0.5, 1, 2, 4) are in the units of the membrane potentials
(dimensionless), small to moderate beside the learned states' own norm (reported as
``learned_state_norm``); the paper does not give its values.

The perturbed reaches of one norm form one batched, unrecorded rollout (chunked into at most
``chunk_rows`` rows to bound the memory).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import scipy.stats
import torch

from ..networks import EXECUTION_STEPS
from ..training import load_trained
from ..units import MM
from .gramian import (
    eigen_direction_sets,
    execution_system_matrix,
    noise_along_directions,
    observability_gramian,
    trajectory_gramian,
)

__all__ = ["DEFAULT_NORMS", "SIGNS", "GRAMIANS", "execution_weights", "fault_tolerance", "RESULTS"]

RESULTS = "results.json"
DEFAULT_NORMS = (0.5, 1.0, 2.0, 4.0)
SIGNS = ("both", "positive")
GRAMIANS = ("linearized", "trajectory")


def execution_weights(exec_net) -> tuple[torch.Tensor, torch.Tensor]:
    """``(J_e, V_e)`` of an ``ExecutionRNN``, or of a ``OneRNN`` (whose ``J_p`` executes too)."""
    J = getattr(exec_net, "J_e", None)
    if J is None:
        J = exec_net.J_p
    return J.detach(), exec_net.V_e.detach()


def _circle_indices(n_targets, total: int) -> list[int]:
    if isinstance(n_targets, bool) or not isinstance(n_targets, int) or n_targets < 1:
        raise ValueError(f"n_targets must be a positive integer, got {n_targets!r}")
    if n_targets > total or total % n_targets:
        allowed = [k for k in range(1, total + 1) if total % k == 0]
        raise ValueError(
            f"n_targets={n_targets} must divide the {total} circle targets evenly; "
            f"allowed are {allowed}"
        )
    return list(range(0, total, total // n_targets))


def _check_norms(norms) -> tuple[float, ...]:
    try:
        values = tuple(float(r) for r in norms)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"norms must be a sequence of positive numbers, got {norms!r}") from exc
    if not values or not all(math.isfinite(r) and r > 0 for r in values):
        raise ValueError(f"norms must be a non-empty sequence of positive numbers, got {norms!r}")
    if len(set(values)) != len(values):
        raise ValueError(f"norms must be distinct, got {norms!r}")
    return values


def fault_tolerance(
    checkpoint_dir: str | Path,
    out_dir: str | Path,
    norms=DEFAULT_NORMS,
    horizon_s: float | None = None,
    n_targets: int = 8,
    *,
    signs: str = "both",
    gramian: str = "linearized",
    slope: float = 0.8,
    n_sets: int = 25,
    chunk_rows: int = 4000,
    figures: bool = True,
    device: str | torch.device | None = None,
) -> dict:
    """Final hand deviation caused by noise along the Gramian's eigenvector sets (Fig. 12).

    Args:
        checkpoint_dir: a training run directory (holds ``checkpoint.pt``).
        out_dir: directory for ``results.json`` and ``fig12_fault_tolerance.png`` (created).
        norms: Euclidean norms of the noise, potential units (default ``DEFAULT_NORMS``).
        horizon_s: horizon of the Gramian, s (None: infinite for the linearized Gramian, the
            paper's choice, and the execution's t2 = 0.27 s for the trajectory Gramian).
        n_targets: how many of the circle's learned targets (evenly spaced, starting at A)
            receive the noise: 8 (all), 4 (A, C, E, G), 2 or 1.
        signs: ``"both"`` or ``"positive"`` (see the module docstring).
        gramian: ``"linearized"`` (the paper's, eqs. 34-38) or ``"trajectory"`` (linearized
            along the learned reaches, see the module docstring).
        slope: linearization slope of tanh (0.8, eq. 34; linearized Gramian only).
        n_sets: number of eigenvector sets (25 of 8 for N = 200); must divide N.
        chunk_rows: most rows per rollout.
        figures: write Fig. 12.
        device: where the perturbed reaches run (None: CPU); the Gramian is computed on the CPU.

    Returns:
        The dict written to ``results.json``: ``norms``; ``deviation_mm[norm][set]`` (keys are
        the norms as ``f"{norm:g}"``, lists of ``n_sets`` means, mm); ``deviation_max_mm`` the
        same with the max over directions, signs and targets; ``spearman[norm]`` with
        ``rho`` and ``p_value`` of the set index against the mean deviation
        (``scipy.stats.spearmanr``); ``grows_with_norm`` (the mean over sets increases with the
        norm); ``eigenvalues`` (n_sets, set_size) of ``Q``, s; ``predicted_excitation_error``
        ``[norm][set]`` = ``r^2`` times the set's mean eigenvalue, times ``slope^2`` for the
        linearized Gramian (eq. 38); ``gramian``; the targets,
        ``learned_state_norm``, ``baseline_error_mm`` (the unperturbed reaches' errors),
        ``rollouts``, ``wall_time_s`` and the settings.

    Raises:
        ValueError: unusable checkpoint, bad settings, or an unstable linearized network.
    """
    t_start = time.perf_counter()
    values = _check_norms(norms)
    if signs not in SIGNS:
        raise ValueError(f"signs must be one of {SIGNS}, got {signs!r}")
    if gramian not in GRAMIANS:
        raise ValueError(f"gramian must be one of {GRAMIANS}, got {gramian!r}")
    if isinstance(chunk_rows, bool) or not isinstance(chunk_rows, int) or chunk_rows < 1:
        raise ValueError(f"chunk_rows must be a positive integer, got {chunk_rows!r}")
    config, setup, _ = load_trained(checkpoint_dir, device)
    task, reacher = setup.task, setup.reacher
    idx = _circle_indices(n_targets, setup.targets.shape[0])
    targets = setup.targets[idx]
    exec_net = reacher.exec_net
    J, V = (w.cpu() for w in execution_weights(exec_net))
    N = J.shape[0]
    if isinstance(n_sets, bool) or not isinstance(n_sets, int) or n_sets < 1 or N % n_sets:
        raise ValueError(f"n_sets must be a positive divisor of N={N}, got {n_sets!r}")
    set_size = N // n_sets

    dtype = J.dtype
    with torch.no_grad():
        x0 = setup.net.final_state(task.input(targets))  # (k, N) learned states
        p0, _ = reacher.final_hand(x0)
    if gramian == "linearized":
        A_over_tau = execution_system_matrix(J, tau_s=exec_net.tau_s, slope=slope)  # (34)-(35)
        Q = observability_gramian(A_over_tau, V, horizon_s=horizon_s)  # eq. (38)
        factor = slope**2
    else:
        steps = EXECUTION_STEPS if horizon_s is None else max(1, round(horizon_s / exec_net.dt_s))
        Q = trajectory_gramian(exec_net, x0, steps, exec_net.dt_s)
        factor = 1.0  # the exact slopes are inside Q
    sets = eigen_direction_sets(Q, n_sets=n_sets, set_size=set_size)
    dirs = sets.directions.reshape(N, N)  # rows sorted by descending eigenvalue
    if signs == "both":
        dirs = torch.cat([dirs, -dirs])  # (2N, N): +e, then -e
    baseline_err = task.final_error_mm(p0, targets)
    k = len(idx)
    n_dirs = dirs.shape[0]
    rollouts = 0
    deviation, deviation_max, spearman, predicted = {}, {}, {}, {}
    eig_mean = sets.eigenvalues.mean(dim=1)
    for r in values:
        x = noise_along_directions(x0.cpu(), dirs.to(dtype), torch.tensor([r], dtype=dtype))[0]
        x = x.to(x0.device)
        x = x.reshape(n_dirs * k, N)  # direction-major: rows d * k .. d * k + k - 1
        dev = torch.empty(n_dirs * k, dtype=torch.float64)
        with torch.no_grad():
            for a in range(0, x.shape[0], chunk_rows):
                rows = slice(a, min(a + chunk_rows, x.shape[0]))
                p, _ = reacher.final_hand(x[rows])
                ref = p0.repeat(n_dirs, 1)[rows]
                dev[rows] = ((p - ref).norm(dim=-1) / MM).to(device="cpu", dtype=torch.float64)
        rollouts += x.shape[0]
        per_dir = dev.reshape(-1, N, k)  # (signs, N, k)
        per_set = per_dir.permute(1, 0, 2).reshape(n_sets, -1)  # (n_sets, set_size * signs * k)
        key = f"{r:g}"
        mean = per_set.mean(dim=1)
        deviation[key] = mean.tolist()
        deviation_max[key] = per_set.max(dim=1).values.tolist()
        rho, p_value = scipy.stats.spearmanr(np.arange(n_sets), mean.cpu().numpy())
        spearman[key] = {"rho": float(rho), "p_value": float(p_value)}
        predicted[key] = (factor * r**2 * eig_mean).tolist()  # eq. (38): e = factor dx^T Q dx
    overall = [float(np.mean(deviation[f"{r:g}"])) for r in values]
    order = np.argsort(values)
    out = {
        "checkpoint": str(Path(checkpoint_dir)),
        "training_seed": config.seed,
        "norms": list(values),
        "signs": signs,
        "gramian": gramian,
        "slope": slope,
        "horizon_s": horizon_s,
        "tau_s": exec_net.tau_s,
        "n_sets": n_sets,
        "set_size": set_size,
        "targets": [task.target_names[i] for i in idx],
        "targets_m": targets.tolist(),
        "deviation_mm": deviation,
        "deviation_max_mm": deviation_max,
        "mean_deviation_mm": dict(zip(deviation, overall, strict=True)),
        "grows_with_norm": bool(np.all(np.diff(np.asarray(overall)[order]) > 0)),
        "spearman": spearman,
        "eigenvalues": sets.eigenvalues.tolist(),
        "predicted_excitation_error": predicted,
        "learned_state_norm": x0.to(torch.float64).norm(dim=-1).tolist(),
        "baseline_error_mm": baseline_err.tolist(),
        "rollouts": rollouts,
        "dtype": str(dtype).removeprefix("torch."),
    }
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if figures:
        from ..plotting.analysis import plot_fault_tolerance

        plot_fault_tolerance(
            deviation,
            out_dir / "fig12_fault_tolerance.png",
            title=f"noise along the {gramian} Gramian's eigenvectors, {k} targets, signs: {signs}",
        )
    out["wall_time_s"] = time.perf_counter() - t_start
    (out_dir / RESULTS).write_text(json.dumps(out, indent=1))
    return out
