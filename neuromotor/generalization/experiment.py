"""The generalization experiment of Sec. IV-B: new targets reached by a search of the latent space.

``generalize(checkpoint_dir, targets_file, out_dir, ...)`` loads a trained run
(``training.load_trained``), takes the noise-free learned initial states ``x_p(t1)`` of the
basis targets (all eight, or A, C, E, G, or B, D, F, H), builds the rho-dimensional PCA latent
space of them (eqs. 18-20, `LatentSpace`), initializes one CMA-ES mean per new target
(inverse-distance weights over the two nearest and two farthest basis targets, eqs. 22-23, or at
random, Fig. 10) and runs the lock-step search (`CMAESSearch`, eqs. 21-30).

Loss of a candidate ``w`` of target j (eq. 32): decode ``s = V w + s_bar`` (eq. 24), run the
execution network from ``x_e(0) = s`` and the arm (unrecorded, in the networks' dtype, float32
by default) and score the final hand position and velocity with ``task.loss`` against target j.
Every iteration evaluates the ``m * popsize`` candidates of all m targets as one batched
rollout (one call of the loss per iteration).

Output ``out_dir/results.json`` (see `generalize` for the fields), ``reaches.pt`` (the final
reaches: time, hand positions and velocities, targets) and, unless ``figures=False``,
``fig8_trajectories.png`` (final reaches), ``fig9_latent.png`` (the targets' optimal latent
coordinates beside the learned ones) and ``loss_per_iteration.png`` (best loss so far, averaged
over the targets).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import torch

from ..config import encode
from ..training import Setup, load_trained
from .latent import LatentSpace
from .search import (
    CMAESSearch,
    NearestFarthest,
    initial_latent,
    mean_initialization,
    random_initialization,
)

__all__ = [
    "BASES",
    "INITS",
    "parse_basis",
    "learned_states",
    "search_box",
    "generalize",
    "RESULTS",
    "REACHES",
]

RESULTS = "results.json"
REACHES = "reaches.pt"
"""The final reaches (time, hand positions and velocities, targets) as tensors."""
BASES = {"all": "ABCDEFGH", "A,C,E,G": "ACEG", "B,D,F,H": "BDFH"}
"""Named bases of learned targets: the paper's 8 and its two sets of 4 (Fig. 11)."""
INITS = ("idw", "random", "mean")

_SCALE_FLOOR = 1e-3  # per-axis CMA-ES scale floor, relative to the widest axis (rho = n case)


def parse_basis(basis: str, names: tuple[str, ...]) -> tuple[int, ...]:
    """Indices of the basis targets named by ``basis``.

    Args:
        basis: ``"all"`` or comma-separated target names such as ``"A,C,E,G"``.
        names: the task's target names (``CenterOutTask.target_names``).

    Returns:
        Indices into ``names``, in the order given.

    Raises:
        ValueError: unknown or repeated names, or fewer than two targets.
    """
    if not isinstance(basis, str):
        raise ValueError(f"basis must be a string such as 'all' or 'A,C,E,G', got {basis!r}")
    if basis.strip() == "all":
        picked = list(names)
    else:
        picked = [b.strip() for b in basis.split(",") if b.strip()]
    unknown = [b for b in picked if b not in names]
    if unknown:
        raise ValueError(
            f"basis {basis!r} names unknown targets {unknown}; allowed are 'all' or "
            f"comma-separated names from {list(names)} (e.g. 'A,C,E,G' or 'B,D,F,H')"
        )
    if len(set(picked)) != len(picked):
        raise ValueError(f"basis {basis!r} repeats a target")
    if len(picked) < 2:
        raise ValueError(f"basis {basis!r} must name at least 2 learned targets")
    return tuple(names.index(b) for b in picked)


def learned_states(setup: Setup, indices=None) -> tuple[torch.Tensor, torch.Tensor]:
    """Noise-free learned initial states ``x_p(t1)`` of some of the learned targets.

    Args:
        setup: a trained run (``training.load_trained``).
        indices: indices into ``setup.targets`` (None: all).

    Returns:
        targets: (n, 2) their positions, m; states: (n, N) ``x_e(0) = x_p(t1)``, in the
        network's dtype.
    """
    targets = setup.targets if indices is None else setup.targets[list(indices)]
    with torch.no_grad():
        states = setup.net.final_state(setup.task.input(targets))
    return targets, states


def _check_int(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return value


def _search_scale(latent: LatentSpace) -> torch.Tensor:
    """Per-axis CMA-ES scale: the learned coordinates' spread, floored for rho = n."""
    std = latent.coordinate_std.to(torch.float64)
    floor = _SCALE_FLOOR * float(std.max())
    if not floor > 0:
        raise ValueError("the learned states are all equal: the latent space has no spread")
    return std.clamp_min(floor)


def search_box(latent: LatentSpace, margin: float) -> tuple[torch.Tensor, torch.Tensor]:
    """The box the search stays in: the learned coordinates' range widened by ``margin``.

    Per axis, ``[lo - margin * span, hi + margin * span]`` with ``lo``, ``hi`` the smallest and
    largest learned coordinate and ``span = hi - lo`` (floored as the search scale is, for
    rho = n).
    """
    W = latent.W.to(torch.float64)
    lo, hi = W.min(dim=0).values, W.max(dim=0).values
    span = (hi - lo).clamp_min(_SCALE_FLOOR * float((hi - lo).max()))
    return lo - margin * span, hi + margin * span


def generalize(
    checkpoint_dir: str | Path,
    targets_file: str | Path,
    out_dir: str | Path,
    iterations: int = 10,
    popsize: int = 10,
    latent_dim: int = 2,
    init: str = "idw",
    basis: str = "all",
    seed: int = 0,
    sigma0: float | None = None,
    search_margin: float | None = 0.25,
    *,
    figures: bool = True,
    compile_plant: bool = False,
    device: str | torch.device | None = None,
) -> dict:
    """Reach new targets by CMA-ES in the latent space of learned initial states (Sec. IV-B).

    Args:
        checkpoint_dir: a training run directory (holds ``checkpoint.pt``).
        targets_file: CSV of new targets, as for ``evaluate`` (``x_m,y_m`` or
            ``angle_deg,radius_m``).
        out_dir: directory for ``results.json`` and the figures (created).
        iterations: CMA-ES iterations (the paper's 10).
        popsize: candidates per target and iteration, lambda (the paper's 10).
        latent_dim: latent dimension rho, 1 <= rho <= number of basis targets.
        init: ``"idw"`` (inverse-distance weights over the 2 nearest and 2 farthest basis
            targets, eqs. 22-23), ``"random"`` (uniform in the bounding box of the learned
            coordinates, seeded by ``seed``, Fig. 10) or ``"mean"`` (the mean of the learned
            coordinates, the paper's choice for Fig. 11).
        basis: learned targets the latent space is built from: ``"all"``, ``"A,C,E,G"``,
            ``"B,D,F,H"`` or any comma-separated names.
        seed: seeds the CMA-ES samples (and the random initialization); NumPy's global
            generator is neither used nor changed.
        sigma0: initial CMA-ES step size relative to the learned coordinates' spread per axis
            (None: `CMAESSearch`'s default, 0.3).
        search_margin: the search stays in the box of the learned coordinates widened by this
            fraction of their range per axis (`search_box`); None searches the whole plane.
            Not in the paper: far from the learned states the loss has basins of 15-35 mm
            that trapped a few searches started at the mean (docs/experiments/generalization.md).
        figures: write the figures.
        compile_plant: ``Arm.compile()`` the plant for the search rollouts (one compilation
            for the batch size ``m * popsize``, tens of seconds, then faster rollouts).
        device: where the rollouts run (None: CPU); the latent space and the search stay on the
            CPU.

    Returns:
        The dict written to ``out_dir/results.json``: ``targets`` (per target: ``target_m``,
        ``final_error_mm``, ``final_loss`` (m^2), ``best_loss_per_iteration`` (best so far after
        each iteration, m^2), ``w_star``, ``mu0``, ``evaluations``), ``mean_error_mm``,
        ``std_error_mm`` (population std), ``median_error_mm``, ``max_error_mm``,
        ``mean_best_loss_per_iteration``, the reach measures of the final reaches
        (``analysis.reach``: per target ``linearity``, ``speed_profile_r2``, ``speed_peaks``,
        ``final_speed_mps``, also in ``targets``; ``mean_linearity``,
        ``mean_speed_profile_r2``, ``reach_summary``), ``trajectory`` (the task's trajectory
        costs, which the search minimizes with eq. (32), or None), ``wall_time_s`` (the
        search: all iterations with their rollouts), ``total_time_s`` (the whole call),
        ``rollouts``, ``loss_calls``, ``rollouts_per_call``, ``seed`` and the settings
        (``search_box``: the box's lower and upper corners, or None), and ``latent``: the
        basis, the
        ``explained_variance_ratio`` per axis and its ``explained_variance`` sum, the
        ``reconstruction_error`` of each learned state (``||s - decode(encode(s))||``, potential
        units) with its ``relative_reconstruction_error`` (over ``||s - s_bar||``), and
        ``learned_error_mm`` / ``reconstructed_error_mm``: final errors at the basis targets
        from the learned states and from their latent reconstructions.

    Raises:
        ValueError: unusable checkpoint, an empty or malformed targets file, a target outside
            the workspace, ``latent_dim`` larger than the number of basis states, or bad
            settings.
    """
    t_start = time.perf_counter()
    _check_int("iterations", iterations, 1)
    _check_int("popsize", popsize, 2)
    _check_int("latent_dim", latent_dim, 1)
    _check_int("seed", seed, 0)
    if search_margin is not None and not (
        isinstance(search_margin, (int, float))
        and math.isfinite(search_margin)
        and search_margin >= 0
    ):
        raise ValueError(
            f"search_margin must be a finite number >= 0 or None, got {search_margin!r}"
        )
    if init not in INITS:
        raise ValueError(f"init must be one of {INITS}, got {init!r}")
    search = CMAESSearch(
        popsize=popsize,
        iterations=iterations,
        seed=seed,
        **({} if sigma0 is None else {"sigma0": sigma0}),
    )
    config, setup, _ = load_trained(checkpoint_dir, device)
    task, reacher = setup.task, setup.reacher
    names = task.target_names
    idx = parse_basis(basis, names)
    if latent_dim > len(idx):
        raise ValueError(
            f"latent_dim={latent_dim} is larger than the number of learned states "
            f"({len(idx)}, basis {basis!r}); choose 1 <= latent_dim <= {len(idx)}"
        )
    dtype = next(reacher.exec_net.buffers()).dtype
    targets = task.read_targets_csv(targets_file, dtype=torch.float64)  # ValueError if bad
    m = targets.shape[0]
    targets_net = targets.to(dtype)

    dev = setup.net.J_p.device
    basis_targets, states = (t.cpu() for t in learned_states(setup, idx))
    latent = LatentSpace.fit(states.to(torch.float64), latent_dim)  # eqs. (18)-(20)
    latent_net = latent.to(dtype)

    if init == "idw":
        mu0 = initial_latent(targets, basis_targets.to(torch.float64), latent.W, NearestFarthest())
    elif init == "mean":
        mu0 = mean_initialization(m, latent.W)
    else:
        mu0 = random_initialization(m, latent.W, torch.Generator().manual_seed(seed))

    if compile_plant:
        setup.arm.compile()

    calls: list[int] = []

    def loss_fn(W: torch.Tensor, target_index: torch.Tensor) -> torch.Tensor:
        calls.append(W.shape[0])
        with torch.no_grad():
            x_e0 = latent_net.decode(W.to(dtype)).to(dev)  # eq. (24)
            goal = targets_net[target_index].to(dev)
            loss = reacher.loss_from_initial_states(x_e0, goal)  # eq. (32)
        return loss.to(device="cpu", dtype=torch.float64)

    t0 = time.perf_counter()
    box = None if search_margin is None else search_box(latent, float(search_margin))
    result = search.run(loss_fn, mu0, scale=_search_scale(latent), bounds=box)
    search_time = time.perf_counter() - t0

    with torch.no_grad():
        x_best = latent_net.decode(result.w_best.to(dtype)).to(dev)
        goal = targets_net.to(dev)
        o = reacher.outcome(x_best, goal)
        reach = reacher.reach(x_best)  # recorded: the measures, the figures and REACHES
        final_loss = o.loss.to(device="cpu", dtype=torch.float64)
        final_err = o.error_mm.to(device="cpu", dtype=torch.float64)
        learned_err = reacher.final_error_mm(states.to(dev), basis_targets.to(dev)).cpu()
        recon = latent_net.decode(latent_net.encode(states))
        recon_err_mm = reacher.final_error_mm(recon.to(dev), basis_targets.to(dev)).cpu()
    recon_err = latent.reconstruction_error(states.to(torch.float64))
    spread = (states.to(torch.float64) - latent.mean).norm(dim=-1)
    best_so_far = result.best_loss_so_far  # (iterations, m)
    evr = latent.explained_variance_ratio

    from ..analysis.reach import measure_trajectory

    measures = measure_trajectory(reach.trajectory, goal, task.start_hand(dtype=dtype).to(dev))
    per_reach = measures.per_reach()
    per_target = [
        {
            "target_m": targets[j].tolist(),
            "final_error_mm": float(final_err[j]),
            "final_speed_mps": per_reach["final_speed_mps"][j],
            "linearity": per_reach["linearity"][j],
            "speed_profile_r2": per_reach["speed_profile_r2"][j],
            "speed_peaks": per_reach["speed_peaks"][j],
            "final_loss": float(final_loss[j]),
            "best_loss_per_iteration": best_so_far[:, j].tolist(),
            "w_star": result.w_best[j].tolist(),
            "mu0": result.mu0[j].tolist(),
            "evaluations": int(result.evaluations[j]),
        }
        for j in range(m)
    ]
    out = {
        "checkpoint": str(Path(checkpoint_dir)),
        "targets_file": str(Path(targets_file)),
        "seed": seed,
        "iterations": iterations,
        "popsize": popsize,
        "latent_dim": latent_dim,
        "init": init,
        "sigma0": search.sigma0,
        "search_margin": search_margin,
        "search_box": None if box is None else [box[0].tolist(), box[1].tolist()],
        "dtype": str(dtype).removeprefix("torch."),
        "training_seed": config.seed,
        "n_targets": m,
        "targets": per_target,
        "mean_error_mm": float(final_err.mean()),
        "std_error_mm": float(final_err.std(unbiased=False)),
        "median_error_mm": float(final_err.median()),
        "max_error_mm": float(final_err.max()),
        "mean_best_loss_per_iteration": best_so_far.mean(dim=1).tolist(),
        **measures.metrics(),
        "final_speed_mps": per_reach["final_speed_mps"],
        "trajectory": None if task.trajectory is None else encode(task.trajectory),
        "wall_time_s": search_time,
        "total_time_s": time.perf_counter() - t_start,
        "rollouts": int(sum(calls)),
        "loss_calls": len(calls),
        "rollouts_per_call": calls[0],
        "latent": {
            "basis": [names[i] for i in idx],
            "basis_targets_m": basis_targets.tolist(),
            "explained_variance_ratio": evr.tolist(),
            "explained_variance": float(evr.sum()),
            "eigenvalues": latent.eigenvalues.tolist(),
            "reconstruction_error": recon_err.tolist(),
            "relative_reconstruction_error": (recon_err / spread.clamp_min(1e-30)).tolist(),
            "learned_state_norm": states.to(torch.float64).norm(dim=-1).tolist(),
            "learned_coordinates": latent.W.tolist(),
            "learned_error_mm": learned_err.tolist(),
            "reconstructed_error_mm": recon_err_mm.tolist(),
        },
    }
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    tr = reach.trajectory
    torch.save(
        {
            "time_s": tr.time_s.cpu(),
            "hand_position_m": tr.hand_position_m.cpu(),
            "hand_velocity_mps": tr.hand_velocity_mps.cpu(),
            "targets_m": targets.cpu(),
        },
        out_dir / REACHES,
    )
    if figures:
        _write_figures(setup, latent_net, result, targets, out, out_dir)
        out["total_time_s"] = time.perf_counter() - t_start
    (out_dir / RESULTS).write_text(json.dumps(out, indent=1))
    return out


def _write_figures(setup, latent_net, result, targets, out, out_dir):
    from ..plotting.generalization import plot_latent_coordinates, plot_loss_per_iteration
    from ..plotting.learning import plot_reaches

    dtype = latent_net.V.dtype
    with torch.no_grad():
        dev = setup.net.J_p.device
        reach = setup.reacher.reach(latent_net.decode(result.w_best.to(dtype)).to(dev))
    start = setup.task.start_hand(dtype=torch.float64).cpu().numpy()
    m = targets.shape[0]
    labels = [str(i + 1) for i in range(m)] if m <= 12 else [""] * m
    plot_reaches(
        reach.trajectory.hand_position_m.to(torch.float64).cpu().numpy(),
        targets.cpu().numpy(),
        start,
        labels,
        out_dir / "fig8_trajectories.png",
        title=(
            f"{targets.shape[0]} new targets after {out['iterations']} CMA-ES iterations: "
            f"{out['mean_error_mm']:.2f} +- {out['std_error_mm']:.2f} mm"
        ),
    )
    radius = (targets - torch.as_tensor(start)).norm(dim=-1)
    plot_latent_coordinates(
        result.w_best.cpu().numpy(),
        radius.cpu().numpy(),
        latent_net.W.to(torch.float64).cpu().numpy(),
        out["latent"]["basis"],
        out_dir / "fig9_latent.png",
    )
    curve = torch.tensor(out["mean_best_loss_per_iteration"])
    if math.isfinite(float(curve.sum())):
        plot_loss_per_iteration(
            {out["init"]: [curve.cpu().numpy()]},
            out_dir / "loss_per_iteration.png",
            title=f"best loss so far, mean over {targets.shape[0]} targets",
        )
