"""The generalization experiment of Sec. IV-B: new targets reached from the latent space.

``generalize(checkpoint_dir, targets_file, out_dir, settings)`` loads a trained run
(``training.load_trained``), takes the noise-free learned initial states ``x_p(t1)`` of the
basis targets (all eight, or A, C, E, G, or B, D, F, H), builds the rho-dimensional PCA latent
space of them (eqs. 18-20, `LatentSpace`), finds a first guess mu^0 per new target and refines it
with one of three search methods, all targets batched:

- first guess (``init``): ``"library"`` (an `InitialStateLibrary` of known reaches: the learned
  coordinates and a one-off sweep of the search box, grown by every solved target), ``"idw"``
  (the paper's eqs. 22-23 over the two nearest and two farthest learned targets), ``"mean"``
  (the mean of the learned coordinates, Fig. 11) or ``"random"`` (uniform in their box, Fig. 10);
- search (``method``): ``"cmaes"`` (eqs. 21-30, lambda candidates per target and iteration),
  ``"gradient"`` (Levenberg-Marquardt on the residuals of eq. 32, `GradientSearch`) or
  ``"zero-shot"`` (the first guess itself, no search).

Every candidate is scored by ``Reacher.outcome`` on the decoded state (eq. 24), loss eq. (32);
the reported error is the final position error of the loss-optimal candidate. Named settings:
`SearchSettings.paper` (the paper's pipeline: inverse distance over the learned states,
CMA-ES in the whole plane), `SearchSettings.paper_bounded` (the same inside the learned
coordinates' box) and the defaults (`SearchSettings()`).

Output ``out_dir/results.json`` (see `generalize` for the fields), ``reaches.pt`` (the final
reaches: time, hand positions and velocities, targets) and, unless ``figures=False``,
``fig8_trajectories.png`` (final reaches), ``fig9_latent.png`` (the targets' latent coordinates
beside the learned ones), ``loss_per_iteration.png`` and, with a library, ``library_map.png``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from ..config import encode, register
from ..plant.arm import fast_compile_options
from ..training import Setup, load_trained
from .gradient import SEARCH_METHODS, search_method
from .latent import LatentSpace
from .library import PREDICTIONS, SOURCES, InitialStateLibrary, build_library, run_fingerprint
from .problem import JACOBIANS, LatentProblem, outcome_in_batches
from .search import NearestFarthest, initial_latent, mean_initialization, random_initialization

__all__ = [
    "BASES",
    "INITS",
    "METHODS",
    "RESULTS",
    "SearchSettings",
    "generalize",
    "learned_states",
    "parse_basis",
    "search_box",
    "open_library",
    "sweep_cache_path",
    "SWEEPS",
    "REACHES",
]

RESULTS = "results.json"
REACHES = "reaches.pt"
"""The final reaches (time, hand positions and velocities, targets) as tensors."""
BASES = {"all": "ABCDEFGH", "A,C,E,G": "ACEG", "B,D,F,H": "BDFH"}
"""Named bases of learned targets: the paper's 8 and its two sets of 4 (Fig. 11)."""
INITS = ("library", "idw", "mean", "random")
METHODS = tuple(SEARCH_METHODS)

_SCALE_FLOOR = 1e-3  # per-axis search scale floor, relative to the widest axis (rho = n case)


@register
@dataclass(frozen=True)
class SearchSettings:
    """How new targets are searched for (the ``generalize`` command's settings).

    Attributes:
        method: ``"cmaes"``, ``"gradient"`` or ``"zero-shot"``.
        init: first guess: ``"library"``, ``"idw"``, ``"mean"`` or ``"random"``.
        latent_dim: latent dimension rho, 1 <= rho <= number of basis states (the gradient search
            and the library need rho <= n - 1, where the learned states have spread).
        iterations: CMA-ES iterations or Levenberg-Marquardt steps (the paper's 10).
        popsize: CMA-ES candidates per target and iteration, lambda (the paper's 10).
        sigma0: CMA-ES initial step relative to the learned coordinates' spread per axis (None:
            0.3 from idw/mean/random starts, ``sigma0_library`` from a library start).
        sigma0_library: CMA-ES initial step from a library start (closer than idw's).
        search_margin: the search stays in the learned coordinates' box widened by this fraction
            of its range per axis; None searches the whole space (the paper).
        basis: learned targets the latent space is built from (``"all"``, ``"A,C,E,G"``, ...).
        seed: seeds CMA-ES, the random start and the sweep's scrambling.
        sweep: points of the library's sweep (>= 1), rolled out once when a library is built.
        sweep_kind: ``"sobol"`` or ``"grid"``.
        sweep_axes: latent axes the sweep spans (the first ones; at most rho).
        prediction: how the library predicts mu^0 (`library.PREDICTIONS`).
        neighbours: library entries per prediction, k.
        local: the prediction uses only entries within this many sweep spacings of the best entry
            in the latent space (one fold of the map to endpoints); None: no such filter.
        jacobian: the gradient search's Jacobian (`problem.JACOBIANS`).
        fd_step: the gradient search's finite-difference shift, relative to the learned
            coordinates' spread per axis.
        lm_trials: damping multipliers the gradient search tries side by side per iteration
            (`GradientSearch.trials`; each costs 1 + rho rollouts per target and iteration).
        jacobian_every: the gradient search takes a fresh Jacobian every this many iterations
            and Broyden's update in between (`GradientSearch.jacobian_every`; 1: every one).
        refresh_on_reject: the gradient search takes a fresh Jacobian after a rejected step
            (`GradientSearch.refresh_on_reject`).
        grow: add every solved target to the library (and save it when a path is given).
    """

    method: str = "gradient"
    init: str = "library"
    latent_dim: int = 4
    iterations: int = 10
    popsize: int = 10
    sigma0: float | None = None
    sigma0_library: float = 0.1
    search_margin: float | None = 0.25
    basis: str = "all"
    seed: int = 0
    sweep: int = 900
    sweep_kind: str = "sobol"
    sweep_axes: int = 2
    prediction: str = "affine"
    neighbours: int = 4
    local: float | None = 2.0
    jacobian: str = "finite-difference"
    fd_step: float = 1e-2
    lm_trials: tuple[float, ...] = (1.0,)
    jacobian_every: int = 1
    refresh_on_reject: bool = False
    grow: bool = True

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.init not in INITS:
            raise ValueError(f"init must be one of {INITS}, got {self.init!r}")
        for name, low in (
            ("latent_dim", 1),
            ("iterations", 1),
            ("popsize", 2),
            ("seed", 0),
            ("sweep_axes", 1),
            ("neighbours", 1),
            ("jacobian_every", 1),
        ):
            _check_int(name, getattr(self, name), low)
        if isinstance(self.sweep, bool) or not isinstance(self.sweep, int) or self.sweep < 1:
            raise ValueError(
                f"sweep (number of sweep points) must be an integer >= 1, got {self.sweep!r}"
            )
        for name in ("sigma0", "sigma0_library"):
            v = getattr(self, name)
            if v is None and name == "sigma0":
                continue
            if isinstance(v, bool) or not (
                isinstance(v, int | float) and math.isfinite(v) and v > 0
            ):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        m = self.search_margin
        if m is not None and (
            isinstance(m, bool) or not (isinstance(m, int | float) and math.isfinite(m) and m >= 0)
        ):
            raise ValueError(f"search_margin must be a finite number >= 0 or None, got {m!r}")
        if self.sweep_kind not in ("sobol", "grid"):
            raise ValueError(f"sweep_kind must be 'sobol' or 'grid', got {self.sweep_kind!r}")
        if self.prediction not in PREDICTIONS:
            raise ValueError(f"prediction must be one of {PREDICTIONS}, got {self.prediction!r}")
        if self.local is not None and (
            isinstance(self.local, bool)
            or not (isinstance(self.local, int | float) and math.isfinite(self.local))
            or self.local <= 0
        ):
            raise ValueError(f"local must be None or a number > 0, got {self.local!r}")
        if self.jacobian not in JACOBIANS:
            raise ValueError(f"jacobian must be one of {JACOBIANS}, got {self.jacobian!r}")
        if not isinstance(self.basis, str):
            raise ValueError(
                f"basis must be a string such as 'all' or 'A,C,E,G', got {self.basis!r}"
            )

    @classmethod
    def paper(cls, **changes) -> SearchSettings:
        """The paper's pipeline: rho = 2, eqs. (22)-(23) over the learned states, CMA-ES in the
        whole plane."""
        base = {"method": "cmaes", "init": "idw", "latent_dim": 2, "search_margin": None}
        return cls(**{**base, **changes})

    @classmethod
    def paper_bounded(cls, **changes) -> SearchSettings:
        """The paper's pipeline with the search kept in the learned coordinates' box (0.25)."""
        return cls.paper(**{"search_margin": 0.25, **changes})

    @property
    def uses_library(self) -> bool:
        return self.init == "library"


PIPELINES = {
    "default": SearchSettings,
    "paper": SearchSettings.paper,
    "paper-bounded": SearchSettings.paper_bounded,
}
"""Named settings (``neuromotor generalize --pipeline NAME``)."""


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


def search_scale(latent: LatentSpace) -> torch.Tensor:
    """Per-axis search scale: the learned coordinates' spread, floored for rho = n."""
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


_COMPILE_MIN_BATCH = 256
_COMPILE_MIN_ROLLOUTS = 2_000


def search_gains_from_compiling(batch: int, iterations: int) -> bool:
    """Whether ``generalize`` compiles the plant by default: a batch of at least 256 rollouts
    and at least 2 000 rollouts in all (the paper's 40 targets x 10 candidates x 10 iterations:
    yes; the quick reproduction's 8 x 10 x 3: no, where a cold compilation would cost more than
    the search)."""
    return batch >= _COMPILE_MIN_BATCH and batch * iterations >= _COMPILE_MIN_ROLLOUTS


@dataclass
class _Run:
    """What `generalize` and the studies share: a loaded run and its latent space."""

    config: object
    setup: Setup
    basis: tuple[str, ...]
    basis_targets: torch.Tensor
    states: torch.Tensor
    latent: LatentSpace
    fingerprint: dict


def load_run(checkpoint_dir, basis: str, latent_dim: int, device=None) -> _Run:
    """Load a trained run and fit the latent space of its basis states (eqs. 18-20).

    Raises:
        ValueError: an unusable checkpoint, a bad basis, or ``latent_dim`` larger than the number
            of basis states.
    """
    config, setup, _ = load_trained(checkpoint_dir, device)
    names = setup.task.target_names
    idx = parse_basis(basis, names)
    if latent_dim > len(idx):
        raise ValueError(
            f"latent_dim={latent_dim} is larger than the number of learned states "
            f"({len(idx)}, basis {basis!r}); choose 1 <= latent_dim <= {len(idx)}"
        )
    basis_targets, states = (t.cpu() for t in learned_states(setup, idx))
    latent = LatentSpace.fit(states.to(torch.float64), latent_dim)
    fp = run_fingerprint(setup.reacher.exec_net, config.seed)
    return _Run(config, setup, tuple(names[i] for i in idx), basis_targets, states, latent, fp)


def open_library(
    run: _Run,
    settings: SearchSettings,
    path: str | Path | None,
    batch_rows: int | None = None,
    cache: str | Path | None = None,
) -> tuple[InitialStateLibrary, int]:
    """The library of a search: loaded from ``path`` if it exists, else built (learned + sweep).

    Args:
        run: the trained run.
        settings: the search (its sweep settings).
        path: a library file (`InitialStateLibrary.save`); loaded if it exists.
        batch_rows: as for `reach_ends`.
        cache: a file for the built library (learned entries and the sweep, nothing solved),
            e.g. `sweep_cache_path`: read instead of rolling the sweep out again when it exists
            and belongs to this run and latent space, written after a build otherwise (a file
            that cannot be written is skipped). None: no cache.

    Returns:
        (library, rollouts spent on it: 0 when loaded from ``path``; the learned entries and the
        sweep when built or read from ``cache``, whose reaches were once rolled out for it).
    """
    if path is not None and Path(path).exists():
        lib = InitialStateLibrary.load(path, run.latent, run.fingerprint)
        _check_basis(lib, run, path)
        return lib, 0
    rho, n = run.latent.rho, run.latent.n_states
    if rho > n - 1:
        raise ValueError(
            f"a library needs latent_dim <= {n - 1} (the learned states' spread), got {rho}"
        )
    if cache is not None and Path(cache).is_file():
        try:
            lib = InitialStateLibrary.load(cache, run.latent, run.fingerprint)
            _check_basis(lib, run, cache)
        except ValueError:
            lib = None  # a stale or damaged cache is rebuilt and overwritten
        if lib is not None and lib.count("solved") == 0:
            return lib, lib.size
    box = search_box(run.latent, 0.25 if settings.search_margin is None else settings.search_margin)
    lib = build_library(
        run.setup.reacher, run.latent, run.fingerprint, run.basis, settings.sweep, box,
        settings.sweep_kind, settings.sweep_axes, settings.seed, batch_rows,
    )  # fmt: skip
    if cache is not None:
        try:
            lib.save(cache)
        except OSError:
            pass  # a read-only run directory: the sweep is rolled out again next time
    return lib, lib.size


def _check_basis(lib: InitialStateLibrary, run: _Run, path) -> None:
    if lib.basis != run.basis:
        raise ValueError(
            f"library file {str(path)!r} was built on the basis {','.join(lib.basis)}, "
            f"this search uses {','.join(run.basis)}"
        )


SWEEPS = "sweeps"
"""Folder of a run directory where `generalize` keeps its sweeps (`sweep_cache_path`)."""


def sweep_cache_path(
    checkpoint_dir: str | Path,
    run: _Run,
    settings: SearchSettings,
    batch_rows: int | None = None,
    plant: str = "eager",
) -> Path:
    """Where `generalize` keeps the sweep of a run: ``<run>/sweeps/<key>.pt``.

    The key is a hash of everything the sweep's reaches depend on: the basis, rho, the sweep's
    size, kind, axes, seed and box, the network's dtype and device, the rollout batch and the
    number of torch threads (which changes the rounding of the matmuls) and how the plant runs
    (``plant``: ``"eager"``, ``"inductor"`` or ``"aot"``). The file holds an
    `InitialStateLibrary` with the run's fingerprint, checked when read.
    """
    ref = next(run.setup.reacher.exec_net.buffers())
    key = {
        "basis": list(run.basis),
        "latent_dim": run.latent.rho,
        "sweep": settings.sweep,
        "sweep_kind": settings.sweep_kind,
        "sweep_axes": settings.sweep_axes,
        "seed": settings.seed,
        "margin": 0.25 if settings.search_margin is None else float(settings.search_margin),
        "dtype": str(ref.dtype),
        "device": ref.device.type,
        "batch_rows": batch_rows,
        "plant": plant,
        "threads": torch.get_num_threads(),
        "exec": run.fingerprint["execution_network_sha256"],
    }
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
    return Path(checkpoint_dir) / SWEEPS / f"sweep-{digest}.pt"


def _first_guess(run, settings, targets, library) -> torch.Tensor:
    m = targets.shape[0]
    if settings.init == "library":
        return library.predict(
            targets, settings.prediction, settings.neighbours, settings.local
        ).mu0
    if settings.init == "idw":
        return initial_latent(
            targets, run.basis_targets.to(torch.float64), run.latent.W, NearestFarthest()
        )  # eqs. (22)-(23)
    if settings.init == "mean":
        return mean_initialization(m, run.latent.W)
    return random_initialization(m, run.latent.W, torch.Generator().manual_seed(settings.seed))


def _method(settings: SearchSettings):
    if settings.method == "cmaes":
        sigma0 = settings.sigma0
        if sigma0 is None:
            sigma0 = settings.sigma0_library if settings.uses_library else 0.3
        return search_method(
            "cmaes",
            popsize=settings.popsize,
            iterations=settings.iterations,
            sigma0=sigma0,
            seed=settings.seed,
        )
    if settings.method == "gradient":
        return search_method(
            "gradient",
            iterations=settings.iterations,
            jacobian=settings.jacobian,
            fd_step=settings.fd_step,
            trials=tuple(settings.lm_trials),
            jacobian_every=settings.jacobian_every,
            refresh_on_reject=settings.refresh_on_reject,
        )
    return search_method("zero-shot")


@dataclass(frozen=True, eq=False)
class PreparedSearch:
    """A search ready to run: ``method.run(problem, mu0, scale, bounds)`` (`prepare_search`)."""

    settings: SearchSettings
    method: object
    problem: LatentProblem
    mu0: torch.Tensor
    scale: torch.Tensor
    bounds: tuple[torch.Tensor, torch.Tensor] | None
    guess_time_s: float


def prepare_search(
    run: _Run, settings: SearchSettings, targets, library=None, batch_rows: int | None = None
) -> PreparedSearch:
    """The method, problem, first guesses, scale and box of a search (nothing rolled out).

    Raises:
        ValueError: a latent dimension the method cannot use, or a library start without one.
    """
    rho, n = run.latent.rho, run.latent.n_states
    if settings.method == "gradient" and rho > n - 1:
        raise ValueError(
            f"the gradient search needs latent_dim <= {n - 1}: the last axis of a latent space of "
            f"{n} states has no spread, got latent_dim={rho}"
        )
    if settings.uses_library and library is None:
        raise ValueError("init 'library' needs a library (InitialStateLibrary)")
    problem = LatentProblem(run.setup.reacher, run.latent, targets, batch_rows)
    method = _method(settings)
    t0 = time.perf_counter()
    mu0 = _first_guess(run, settings, targets, library)
    box = None
    if settings.search_margin is not None:
        box = search_box(run.latent, float(settings.search_margin))
        mu0 = torch.minimum(torch.maximum(mu0, box[0]), box[1])
    return PreparedSearch(
        settings, method, problem, mu0, search_scale(run.latent), box, time.perf_counter() - t0
    )


def finish_search(prep: PreparedSearch, result, search_time_s: float) -> dict:
    """The reaches from ``w*`` (one more batched rollout) and what `search_targets` returns."""
    search_rollouts = prep.problem.rollouts.clone()
    best = prep.problem.outcome(result.w_best, torch.arange(prep.problem.m))
    return {
        "problem": prep.problem,
        "result": result,
        "outcome": best,
        "mu0": prep.mu0,
        "search_time_s": search_time_s,
        "search_rollouts": search_rollouts,
    }


def search_targets(
    run: _Run, settings: SearchSettings, targets, library=None, batch_rows: int | None = None
) -> dict:
    """First guess and search for ``targets`` (m, 2) m in ``run``'s latent space (no files).

    Returns:
        dict with ``problem`` (`LatentProblem`, its rollout count), ``result`` (`SearchResult`),
        ``outcome`` (the reaches from ``w*``), ``mu0``, ``search_time_s`` (first guess and
        search) and ``search_rollouts`` (per target, the final reaches not included).
    """
    prep = prepare_search(run, settings, targets, library, batch_rows)
    t0 = time.perf_counter()
    result = prep.method.run(prep.problem, prep.mu0, scale=prep.scale, bounds=prep.bounds)
    return finish_search(prep, result, prep.guess_time_s + time.perf_counter() - t0)


def generalize(
    checkpoint_dir: str | Path,
    targets_file: str | Path,
    out_dir: str | Path,
    settings: SearchSettings | None = None,
    *,
    library: str | Path | None = None,
    figures: bool = True,
    reuse_sweep: bool = True,
    compile_plant: bool | str | None = None,
    batch_rows: int | None = None,
    device: str | torch.device | None = None,
    **changes,
) -> dict:
    """Reach new targets from the latent space of learned initial states (Sec. IV-B).

    Args:
        checkpoint_dir: a training run directory (holds ``checkpoint.pt``).
        targets_file: CSV of new targets, as for ``evaluate`` (``x_m,y_m`` or
            ``angle_deg,radius_m``).
        out_dir: directory for ``results.json`` and the figures (created).
        settings: the search (`SearchSettings()`, the defaults, if None).
        library: path of the initial-state library: loaded when it exists (and checked against
            the run and the latent space), else built; grown by the solved targets and saved
            there (``settings.grow``). None: a library is built in memory when ``init`` is
            ``"library"`` and not kept.
        figures: write the figures (after ``results.json``).
        reuse_sweep: keep the library's sweep with the run (`sweep_cache_path`: a file under
            ``checkpoint_dir/sweeps/``) and read it instead of rolling it out again when the
            same sweep was made before; the reported rollouts still count it. False: roll it
            out every time and keep nothing.
        compile_plant: compile the plant for the search rollouts with the fastest measured
            options for one batch size (``plant.arm.fast_compile_options``); every rollout call
            then has ``batch_rows`` rows (``m * popsize`` if not given), padded where needed.
            One compilation, tens of seconds cold and seconds from the cache
            (``plant/compile_cache.py``). None (default): compile a CMA-ES search large enough to
            gain from it (`search_gains_from_compiling`: the paper's 40 targets x 10 x 10 yes,
            the quick reproduction's no), run other searches eagerly. The choice depends only on
            the sizes, so a search gives the same numbers whatever the state of the cache.
            ``"aot"``: the plant compiled ahead of time for ``batch_rows`` rows (``m`` if not
            given; `aot_plant.aot_plant`): minutes to build once, tens of milliseconds to load
            in a later process.
        batch_rows: roll out in calls of exactly this many rows (None: as they come).
        device: where the rollouts run (None: CPU); the latent space and the search stay on the
            CPU.
        **changes: fields of `SearchSettings` to change (e.g. ``iterations=5``).

    Returns:
        The dict written to ``out_dir/results.json``: the settings (``method``, ``init``,
        ``latent_dim``, ...), ``targets`` (per target: ``target_m``, ``final_error_mm``,
        ``final_speed_mps``, ``final_loss`` (m^2), ``best_loss_per_iteration`` (best so far after
        each iteration, m^2), ``best_error_mm_per_iteration``, ``w_star``, ``mu0``,
        ``evaluations``), ``mean_error_mm``, ``std_error_mm`` (population std),
        ``median_error_mm``, ``max_error_mm``, ``mean_final_speed_mps``, the reach measures of
        the final reaches (``analysis.reach``: per target ``linearity``, ``speed_profile_r2``,
        ``speed_peaks``, ``final_speed_mps``, also in ``targets``; ``mean_linearity``,
        ``mean_speed_profile_r2``, ``reach_summary``), ``trajectory`` (the task's trajectory
        costs, which the search minimizes with eq. (32), or None),
        ``mean_best_loss_per_iteration``, ``mean_error_mm_per_iteration``, ``wall_time_s`` (the
        search with the library's sweep, without loading), ``sweep_time_s`` (building or reading
        it), ``cpu_time_s`` (the process's CPU time over the same span and the reaches from ``w*``:
        on one thread, what ``wall_time_s`` would be on an idle machine), ``sweep_file`` and
        ``sweep_reused`` (`sweep_cache_path`), ``total_time_s``,
        ``rollouts`` (rollout-equivalents of the search), ``sweep_rollouts``,
        ``rollouts_per_target`` (search plus the sweep's share), ``loss_calls``,
        ``rollouts_per_call``, ``library_size`` (entries the first guesses came from, 0 without
        a library), ``library_size_after``, ``library_sources``, ``search_box`` and
        ``latent``: the basis, the ``explained_variance_ratio`` per axis and its
        ``explained_variance`` sum, the ``reconstruction_error`` of each learned state with its
        ``relative_reconstruction_error``, and ``learned_error_mm`` /
        ``reconstructed_error_mm`` at the basis targets.

    Raises:
        ValueError: unusable checkpoint or library file, an empty or malformed targets file, a
            target outside the workspace, ``latent_dim`` outside what the method allows, or bad
            settings.
    """
    t_start = time.perf_counter()
    settings = SearchSettings() if settings is None else settings
    if not isinstance(settings, SearchSettings):
        raise ValueError(f"settings must be SearchSettings, got {type(settings).__name__}")
    settings = dataclasses.replace(settings, **changes)  # validated
    run = load_run(checkpoint_dir, settings.basis, settings.latent_dim, device)
    setup = run.setup
    targets = setup.task.read_targets_csv(targets_file, dtype=torch.float64)  # ValueError if bad
    m = targets.shape[0]
    if compile_plant is None:
        compile_plant = settings.method == "cmaes" and search_gains_from_compiling(
            m * settings.popsize, settings.iterations
        )
    if compile_plant not in (True, False, "aot"):
        raise ValueError(f"compile_plant must be None, True, False or 'aot', got {compile_plant!r}")
    plant = "eager"
    if compile_plant == "aot":
        from .aot_plant import aot_plant

        batch_rows = batch_rows or m
        if aot_plant(setup.arm, setup.reacher.start_state(batch_rows)) is not None:
            plant = "aot"
    elif compile_plant:
        batch_rows = batch_rows or m * settings.popsize
        setup.arm.compile(**fast_compile_options(batch_rows))
        plant = "inductor"
    t_load, cpu_load = time.perf_counter(), time.process_time()

    lib, sweep_rollouts, cache, sweep_reused = None, 0, None, False
    if settings.uses_library or library is not None:
        if reuse_sweep:
            cache = sweep_cache_path(checkpoint_dir, run, settings, batch_rows, plant)
        stamp = cache.stat().st_mtime_ns if cache is not None and cache.is_file() else None
        lib, sweep_rollouts = open_library(run, settings, library, batch_rows, cache)
        sweep_reused = (
            stamp is not None and sweep_rollouts > 0 and cache.stat().st_mtime_ns == stamp
        )  # read, not rebuilt (a stale cache is rewritten)
    sweep_time = time.perf_counter() - t_load
    found = search_targets(
        run, settings, targets, lib if settings.uses_library else None, batch_rows
    )
    wall = sweep_time + found["search_time_s"]
    cpu = time.process_time() - cpu_load
    result, best, problem = found["result"], found["outcome"], found["problem"]
    size_before = 0 if lib is None else lib.size
    if lib is not None and settings.grow:
        lib = lib.extend(result.w_best, best.hand_pos, best.hand_vel, "solved")
        if library is not None:
            lib.save(library)

    errors_per_it = _error_per_iteration(problem, result)
    final_err, final_speed = best.error_mm, best.hand_vel.norm(dim=-1)
    best_so_far = result.best_loss_so_far  # (iterations, m)
    search_rollouts = found["search_rollouts"]
    from ..analysis.reach import measure_trajectory

    with torch.no_grad(), setup.arm.eager():  # one more batch size: not worth compiling
        x_best, goal = problem.decode_rows(result.w_best, torch.arange(m))
        reach = setup.reacher.reach(x_best)  # recorded: the measures, the figures and REACHES
    start = setup.task.start_hand(dtype=reach.trajectory.hand_position_m.dtype).to(goal.device)
    measures = measure_trajectory(reach.trajectory, goal, start)
    per_reach = measures.per_reach()
    per_target = [
        {
            "target_m": targets[j].tolist(),
            "final_error_mm": float(final_err[j]),
            "final_speed_mps": float(final_speed[j]),
            "linearity": per_reach["linearity"][j],
            "speed_profile_r2": per_reach["speed_profile_r2"][j],
            "speed_peaks": per_reach["speed_peaks"][j],
            "final_loss": float(best.loss[j]),
            "best_loss_per_iteration": best_so_far[:, j].tolist(),
            "best_error_mm_per_iteration": errors_per_it[:, j].tolist(),
            "w_star": result.w_best[j].tolist(),
            "mu0": result.mu0[j].tolist(),
            "evaluations": int(result.evaluations[j]),
            "rollouts": float(search_rollouts[j]),
        }
        for j in range(m)
    ]
    box = None if settings.search_margin is None else search_box(run.latent, settings.search_margin)
    out = {
        "checkpoint": str(Path(checkpoint_dir)),
        "targets_file": str(Path(targets_file)),
        **dataclasses.asdict(settings),
        "library_file": None if library is None else str(Path(library)),
        "search_box": None if box is None else [box[0].tolist(), box[1].tolist()],
        "dtype": str(problem.dtype).removeprefix("torch."),
        "plant": plant,
        "batch_rows": batch_rows,
        "training_seed": run.config.seed,
        "n_targets": m,
        "targets": per_target,
        "mean_error_mm": float(final_err.mean()),
        "std_error_mm": float(final_err.std(unbiased=False)),
        "median_error_mm": float(final_err.median()),
        "max_error_mm": float(final_err.max()),
        "mean_final_speed_mps": float(final_speed.mean()),
        "mean_best_loss_per_iteration": best_so_far.mean(dim=1).tolist(),
        "mean_error_mm_per_iteration": errors_per_it.mean(dim=1).tolist(),
        "wall_time_s": wall,
        "cpu_time_s": cpu,
        "sweep_time_s": sweep_time,
        "load_time_s": t_load - t_start,
        "rollouts": float(search_rollouts.sum()),
        "sweep_rollouts": sweep_rollouts,
        "sweep_file": None if cache is None else str(cache),
        "sweep_reused": sweep_reused,
        "rollouts_per_target": float(search_rollouts.mean()) + sweep_rollouts / m,
        "loss_calls": len(problem.calls) - 1,
        "rollouts_per_call": problem.calls[0],
        "library_size": size_before if settings.uses_library else 0,
        "library_size_after": 0 if lib is None else lib.size,
        "library_sources": {} if lib is None else {s: lib.count(s) for s in SOURCES},
        "latent": _latent_summary(run, batch_rows if plant != "eager" else None),
        **measures.metrics(),
        "final_speed_mps": per_reach["final_speed_mps"],
        "trajectory": None if setup.task.trajectory is None else encode(setup.task.trajectory),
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
    out["total_time_s"] = time.perf_counter() - t_start
    (out_dir / RESULTS).write_text(json.dumps(out, indent=1))
    if figures:  # after the results: a reader of results.json does not wait for matplotlib
        _write_figures(run, result, reach, targets, out, out_dir, lib)
    return out


def _error_per_iteration(problem: LatentProblem, result) -> torch.Tensor:
    """(iterations, m) final error (mm) of the best-so-far candidate after each iteration.

    Looked up in the problem's log of evaluated rows (no extra rollouts).
    """
    lookup = problem.error_lookup()
    it, m = result.losses.shape[:2]
    flat_loss = result.losses.reshape(it, m, -1)
    flat_w = result.candidates.reshape(it, m, -1, result.candidates.shape[-1])
    out = torch.empty(it, m, dtype=torch.float64)
    for j in range(m):
        best, err = math.inf, math.nan
        for g in range(it):
            i = int(flat_loss[g, j].argmin())
            if float(flat_loss[g, j, i]) < best:
                best = float(flat_loss[g, j, i])
                err = lookup.get((j, tuple(flat_w[g, j, i].tolist())), math.nan)
            out[g, j] = err
    return out


def _latent_summary(run: _Run, batch_rows: int | None = None) -> dict:
    latent, states, setup = run.latent, run.states, run.setup
    reacher, dev = setup.reacher, setup.net.J_p.device
    latent_net = latent.to(states.dtype)
    with torch.no_grad():
        recon = latent_net.decode(latent_net.encode(states))
        goal = run.basis_targets.to(dev)
        if batch_rows is None:
            learned_err = reacher.final_error_mm(states.to(dev), goal).cpu()
            recon_err_mm = reacher.final_error_mm(recon.to(dev), goal).cpu()
        else:  # one call of the compiled batch (padded), not two eager ones
            both = torch.cat([states, recon]).to(dev)
            err = outcome_in_batches(reacher, both, torch.cat([goal, goal]), batch_rows).error_mm
            learned_err, recon_err_mm = err.cpu().chunk(2)
    recon_err = latent.reconstruction_error(states.to(torch.float64))
    spread = (states.to(torch.float64) - latent.mean).norm(dim=-1)
    evr = latent.explained_variance_ratio
    return {
        "basis": list(run.basis),
        "basis_targets_m": run.basis_targets.tolist(),
        "explained_variance_ratio": evr.tolist(),
        "explained_variance": float(evr.sum()),
        "eigenvalues": latent.eigenvalues.tolist(),
        "reconstruction_error": recon_err.tolist(),
        "relative_reconstruction_error": (recon_err / spread.clamp_min(1e-30)).tolist(),
        "learned_state_norm": states.to(torch.float64).norm(dim=-1).tolist(),
        "learned_coordinates": latent.W.tolist(),
        "learned_error_mm": learned_err.tolist(),
        "reconstructed_error_mm": recon_err_mm.tolist(),
    }


def _write_figures(run, result, reach, targets, out, out_dir, lib):
    from ..plotting.generalization import (
        plot_latent_coordinates,
        plot_library_map,
        plot_loss_per_iteration,
    )
    from ..plotting.learning import plot_reaches

    setup = run.setup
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
            f"{m} new targets, {out['method']} ({out['iterations']} iterations): "
            f"{out['mean_error_mm']:.2f} +- {out['std_error_mm']:.2f} mm"
        ),
    )
    radius = (targets - torch.as_tensor(start)).norm(dim=-1)
    plot_latent_coordinates(
        result.w_best.cpu().numpy(),
        radius.cpu().numpy(),
        run.latent.W.to(torch.float64).cpu().numpy(),
        out["latent"]["basis"],
        out_dir / "fig9_latent.png",
    )
    curve = torch.tensor(out["mean_best_loss_per_iteration"])
    if math.isfinite(float(curve.sum())):
        plot_loss_per_iteration(
            {f"{out['method']}, {out['init']} start": [curve.cpu().numpy()]},
            out_dir / "loss_per_iteration.png",
            title=f"best loss so far, mean over {m} targets",
            x_label="iteration",
        )
    if lib is not None:
        plot_library_map(
            lib.hand_pos_m.numpy(),
            lib.source.numpy(),
            SOURCES,
            targets.numpy(),
            start,
            setup.task.radius_m,
            out_dir / "library_map.png",
            title=f"library of {lib.size} reaches (training seed {run.config.seed})",
        )
