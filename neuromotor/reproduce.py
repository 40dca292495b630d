"""``neuromotor reproduce``: every experiment of the paper's Section IV, one command.

``reproduce(out_dir, settings)`` runs, in order (each step in its own folder of ``out_dir``):

1. ``learning/np-two-rnn-seed{s}``: the default training (two RNNs, node perturbation), one run
   per seed; Figs. 4-5 of each run in its folder.
2. ``fig6``: the trained networks on untrained targets of the circle (Fig. 6).
3. ``compare/{one,two}-rnn-seed{s}``: one RNN against two RNNs, the same rule and budget
   (Fig. 7); the budget is ``compare_episodes``, smaller than the main runs' (the full budget
   for both networks and every seed would double the run time).
4. ``bptt/seed{s}``: the same preparation network trained by BPTT through the plant; its loss
   against episodes and wall time beside the main node-perturbation runs.
5. ``generalization``: CMA-ES in the latent space of the seeds' learned states: 40 new targets
   inside the circle after ``iterations`` and ``long_iterations`` iterations (Fig. 8),
   targets on four smaller circles (Fig. 9), inverse-distance against random initialization
   (Fig. 10), latent spaces of 4 against 8 learned states (Fig. 11).
6. ``fault-tolerance``: the observability-Gramian analysis (Fig. 12), with the paper's Gramian;
   ``fault-tolerance-trajectory``: the same with the Gramian linearized along the reaches.
7. ``floor``: the execution network's floor, Table II as written against the chosen
   initialization (first seed), and the chosen one for every seed.

Then ``summary.json`` and ``summary.md`` (each headline number of the paper beside ours) and
``figures/`` (a copy of every figure under the paper's numbering).

Reruns: a finished step leaves its result file (``metrics.json`` / ``results.json``) and is
skipped on the next call with the same settings; an interrupted training resumes from its
checkpoint (the settings are stored in ``settings.json`` and must match). So an interrupted
``reproduce`` called again loses at most the update in progress.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import platform
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

__all__ = ["ReproduceSettings", "reproduce", "SUMMARY_JSON", "SUMMARY_MD"]

SUMMARY_JSON = "summary.json"
SUMMARY_MD = "summary.md"
SETTINGS = "settings.json"
_TARGET_SAMPLE_SEED = 2022  # the 40 new targets inside the circle


def _check_int(name: str, v, minimum: int) -> None:
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {v!r}")


@dataclass(frozen=True)
class ReproduceSettings:
    """What ``reproduce`` runs; the defaults are the full reproduction (``quick()``: CI-sized).

    Attributes:
        seeds: training seeds (each seeds its execution network, preparation network and noise).
        episodes: budget of the main node-perturbation runs (two RNNs), episodes.
        stop_at_error_mm: end a main run early once its noise-free mean error is at most this
            (None: spend the budget).
        eval_every: episodes between noise-free evaluations in every training run.
        compare_episodes: budget of each run of the one-RNN / two-RNN comparison (Fig. 7).
        bptt_episodes: budget of each BPTT run.
        untrained_targets: targets on the circle for Fig. 6, between the learned ones.
        new_targets: targets drawn uniformly inside the circle (Figs. 8, 10, 11).
        iterations: CMA-ES iterations of the headline search (the paper's 10).
        long_iterations: CMA-ES iterations of the long searches (50, Fig. 11).
        popsize: CMA-ES candidates per target and iteration (the paper's 10).
        circle_radii_m: radii of the Fig. 9 circles, m.
        targets_per_circle: targets on each Fig. 9 circle.
        fault_norms: noise norms of the fault-tolerance analysis.
        fault_targets: learned targets perturbed in it (8, 4, 2 or 1).
        floor_iterations: Levenberg-Marquardt iterations of the floor step (None: the default).
        compile_plant: ``torch.compile`` the plant in the training runs.
    """

    seeds: tuple[int, ...] = (0, 1, 2)
    episodes: int = 420_000
    stop_at_error_mm: float | None = None
    eval_every: int = 10_000
    compare_episodes: int = 40_000
    bptt_episodes: int = 8_000
    untrained_targets: int = 20
    new_targets: int = 40
    iterations: int = 10
    long_iterations: int = 50
    popsize: int = 10
    circle_radii_m: tuple[float, ...] = (0.12, 0.10, 0.08, 0.06)
    targets_per_circle: int = 8
    fault_norms: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0)
    fault_targets: int = 8
    floor_iterations: int | None = None
    compile_plant: bool = True

    def __post_init__(self) -> None:
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"seeds must be distinct non-negative integers, got {self.seeds!r}")
        for s in self.seeds:
            _check_int("seed", s, 0)
        for name in (
            "episodes",
            "eval_every",
            "compare_episodes",
            "bptt_episodes",
            "untrained_targets",
            "new_targets",
            "iterations",
            "long_iterations",
            "targets_per_circle",
        ):
            _check_int(name, getattr(self, name), 1)
        _check_int("popsize", self.popsize, 2)
        if self.floor_iterations is not None:
            _check_int("floor_iterations", self.floor_iterations, 1)
        if self.stop_at_error_mm is not None and not self.stop_at_error_mm > 0:
            raise ValueError(f"stop_at_error_mm must be positive, got {self.stop_at_error_mm!r}")
        for r in self.circle_radii_m:
            if not 0 < r < 0.14:
                raise ValueError(f"circle radii must be in (0, 0.14) m, got {r!r}")
        if not self.fault_norms or any(not n > 0 for n in self.fault_norms):
            raise ValueError(f"fault_norms must be positive, got {self.fault_norms!r}")
        if self.fault_targets not in (1, 2, 4, 8):
            raise ValueError(f"fault_targets must be 1, 2, 4 or 8, got {self.fault_targets!r}")

    @classmethod
    def quick(cls) -> ReproduceSettings:
        """A reduced run (one seed, small budgets, no compiling) exercising every step in minutes.

        Its numbers show that the pipeline runs, not the paper's results.
        """
        return cls(
            seeds=(0,),
            episodes=7_920,
            eval_every=2_640,
            compare_episodes=2_640,
            bptt_episodes=48,
            untrained_targets=20,
            new_targets=8,
            iterations=3,
            long_iterations=6,
            targets_per_circle=2,
            fault_norms=(1.0, 4.0),
            fault_targets=2,
            floor_iterations=1,
            compile_plant=False,
        )

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


# ---------------------------------------------------------------------------- steps
@dataclass
class _Run:
    out: Path
    settings: ReproduceSettings
    log: Callable[[str], None]
    progress: bool
    device: torch.device
    results: dict = field(default_factory=dict)
    futures: dict = field(default_factory=dict)  # folder -> Future of a training job

    def path(self, *parts: str) -> Path:
        p = self.out.joinpath(*parts)
        p.parent.mkdir(parents=True, exist_ok=True)
        return p


def _train_job(folder: str, config: dict, device: str, progress: bool, position) -> dict:
    """One training run (top level, so that worker processes can run it): resumed if begun."""
    from .training import CHECKPOINT, TrainingConfig, train

    torch.set_num_threads(1)
    d = Path(folder)
    return train(
        TrainingConfig.from_dict(config),
        d,
        resume=(d / CHECKPOINT).exists(),
        progress=progress,
        device=device,
        bar_position=position,
    )


def _train(run: _Run, folder: str, config) -> dict:
    """Train ``config`` into ``folder``: skipped when finished, resumed when interrupted."""
    from .training import CHECKPOINT, METRICS

    d = run.out / folder
    if (d / METRICS).exists():
        run.log(f"  {folder}: done, reusing {METRICS}")
        return json.loads((d / METRICS).read_text())
    if folder in run.futures:
        run.log(f"  {folder}: waiting for its worker")
        return run.futures.pop(folder).result()
    run.log(f"  {folder}: {'resuming' if (d / CHECKPOINT).exists() else 'training'}")
    return _train_job(str(d), config.to_dict(), str(run.device), run.progress, None)


def _training_jobs(s: ReproduceSettings) -> list[tuple[str, object]]:
    """Every training run of a reproduction, in the order the steps need them."""
    jobs = [(f"learning/np-two-rnn-seed{seed}", _main_config(s, seed)) for seed in s.seeds]
    for seed in s.seeds:
        for network in ("two-rnn", "one-rnn"):
            jobs.append((f"compare/{network}-seed{seed}", _compare_config(s, seed, network)))
    jobs += [(f"bptt/seed{seed}", _bptt_config(s, seed)) for seed in s.seeds]
    return jobs


def _compare_config(s: ReproduceSettings, seed: int, network: str):
    from .training import TrainingConfig

    E = s.compare_episodes
    return TrainingConfig.make(
        "node-perturbation",
        network,
        seed=seed,
        episodes=E,
        eval_every=max(1, E // 20),
        floor_iterations=0,
        compile_plant=s.compile_plant,
    )


def _bptt_config(s: ReproduceSettings, seed: int):
    from .training import TrainingConfig

    return TrainingConfig.make(
        "bptt",
        seed=seed,
        episodes=s.bptt_episodes,
        eval_every=max(8, s.bptt_episodes // 25),
        floor_iterations=0,
        compile_plant=s.compile_plant,
    )


def _main_config(s: ReproduceSettings, seed: int):
    from .training import TrainingConfig

    return TrainingConfig.make(
        "node-perturbation",
        "two-rnn",
        seed=seed,
        episodes=s.episodes,
        eval_every=s.eval_every,
        stop_at_error_mm=s.stop_at_error_mm,
        compile_plant=s.compile_plant,
    )


def _step_learning(run: _Run) -> None:
    s = run.settings
    runs = {}
    for seed in s.seeds:
        runs[seed] = _train(run, f"learning/np-two-rnn-seed{seed}", _main_config(s, seed))
    errors = np.array([runs[k]["final_error_mm"] for k in s.seeds])  # (seeds, 8)
    run.results["learning"] = {
        "seeds": list(s.seeds),
        "episodes": [runs[k]["episodes"] for k in s.seeds],
        "wall_time_s": [runs[k]["wall_time_s"] for k in s.seeds],
        "mean_error_mm_per_seed": errors.mean(1).tolist(),
        "std_error_mm_per_seed": errors.std(1).tolist(),
        "mean_error_mm": float(errors.mean()),
        "std_error_mm": float(errors.std()),
        "first_episode_below_mm": [runs[k]["first_episode_below_mm"] for k in s.seeds],
        "final_error_mm": errors.tolist(),
    }


def _write_targets(path: Path, rows: list[tuple[float, float]], header=("x_m", "y_m")) -> Path:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows([[f"{a:.10g}", f"{b:.10g}"] for a, b in rows])
    return path


def _step_fig6(run: _Run) -> None:
    from .evaluation import evaluate

    s = run.settings
    n = s.untrained_targets
    # offset half a step so that none falls on a learned target (those are 45 deg apart)
    angles = [(k + 0.5) * 360.0 / n for k in range(n)]
    if any(abs((a / 45.0) - round(a / 45.0)) < 1e-9 for a in angles):
        angles = [a + 360.0 / (4 * n) for a in angles]
    f = _write_targets(
        run.path("targets", "fig6_circle.csv"),
        [(a, 0.14) for a in angles],
        header=("angle_deg", "radius_m"),
    )
    out = {}
    for seed in s.seeds:
        res = run.path("fig6", f"seed{seed}.json")
        if res.exists():
            out[seed] = json.loads(res.read_text())
            continue
        out[seed] = evaluate(
            run.out / f"learning/np-two-rnn-seed{seed}",
            f,
            res,
            figure=run.path("fig6", f"fig6_seed{seed}.png"),
            device=run.device,
        )
    errors = np.array([out[k]["final_error_mm"] for k in s.seeds])
    run.results["fig6"] = {
        "n_targets": n,
        "angles_deg": angles,
        "mean_error_mm_per_seed": errors.mean(1).tolist(),
        "mean_error_mm": float(errors.mean()),
        "std_error_mm": float(errors.std()),
    }


def _curve_at(curve: list, episode: float) -> float:
    """Mean loss of an ``eval_curve``-style ``[[episode, loss], ...]`` at ``episode`` (interp)."""
    c = np.asarray(curve, dtype=float)
    return float(np.exp(np.interp(episode, c[:, 0], np.log(c[:, 1]))))


def _step_compare(run: _Run) -> None:
    from .figures_learning import plot_loss_comparison

    s = run.settings
    E = s.compare_episodes
    curves = {"two RNNs": [], "one RNN": []}
    at = {"two RNNs": [], "one RNN": []}
    errors = {"two RNNs": [], "one RNN": []}
    for seed in s.seeds:
        for label, network in (("two RNNs", "two-rnn"), ("one RNN", "one-rnn")):
            m = _train(run, f"compare/{network}-seed{seed}", _compare_config(s, seed, network))
            curves[label].append(np.asarray(m["loss_curve"], dtype=float))
            fractions = (0.25, 0.5, 1.0)
            at[label].append([_curve_at(m["loss_curve"], f * m["episodes"]) for f in fractions])
            errors[label].append(m["mean_error_mm"])
    plot_loss_comparison(
        curves,
        run.path("compare", "fig7_one_vs_two_rnn.png"),
        title=f"node perturbation, {E} episodes per run",
    )
    mean_at = {k: np.exp(np.mean(np.log(np.asarray(v)), axis=0)).tolist() for k, v in at.items()}
    run.results["compare"] = {
        "episodes": E,
        "fractions": [0.25, 0.5, 1.0],
        "mean_loss_at_fraction": mean_at,
        "loss_at_fraction_per_seed": at,
        "final_mean_error_mm": {k: v for k, v in errors.items()},
        "two_faster": bool(
            all(a < b for a, b in zip(mean_at["two RNNs"], mean_at["one RNN"], strict=True))
        ),
    }


def _step_bptt(run: _Run) -> None:
    from .figures_learning import plot_learner_comparison

    s = run.settings
    learners = {"BPTT": [], "node perturbation": []}
    summary = {"BPTT": [], "node perturbation": []}
    for seed in s.seeds:
        learners["BPTT"].append(_train(run, f"bptt/seed{seed}", _bptt_config(s, seed)))
        npm = json.loads((run.out / f"learning/np-two-rnn-seed{seed}/metrics.json").read_text())
        learners["node perturbation"].append(npm)
    for label, ms in learners.items():
        for m in ms:
            summary[label].append(
                {
                    "episodes": m["episodes"],
                    "wall_time_s": m["wall_time_s"],
                    "mean_error_mm": m["mean_error_mm"],
                    "first_episode_below_mm": m["first_episode_below_mm"],
                    "episodes_per_s": m["episodes_per_s"],
                }
            )
    plot_learner_comparison(
        {k: [_eval_xy(m, "episode") for m in v] for k, v in learners.items()},
        {k: [_eval_xy(m, "wall_time_s") for m in v] for k, v in learners.items()},
        run.path("bptt", "bptt_vs_node_perturbation.png"),
    )
    run.results["bptt"] = summary


def _eval_xy(metrics: dict, key: str) -> np.ndarray:
    return np.array([[e[key], e["mean_loss"]] for e in metrics["eval_curve"]], dtype=float)


def _uniform_in_circle(n: int, radius: float, seed: int) -> list[tuple[float, float]]:
    g = torch.Generator().manual_seed(seed)
    u = torch.rand(n, 2, generator=g, dtype=torch.float64)
    r, a = radius * u[:, 0].sqrt(), 2 * math.pi * u[:, 1]
    return [(math.degrees(float(ai)) % 360.0, float(ri)) for ai, ri in zip(a, r, strict=True)]


def _generalize(run: _Run, folder: str, **kw) -> dict:
    from .generalization.experiment import RESULTS, generalize

    d = run.out / "generalization" / folder
    if (d / RESULTS).exists():
        return json.loads((d / RESULTS).read_text())
    return generalize(out_dir=d, device=run.device, **kw)


def _step_generalization(run: _Run) -> None:
    from .figures_generalization import plot_loss_per_iteration

    s = run.settings
    inside = _write_targets(
        run.path("targets", "new_targets_inside.csv"),
        _uniform_in_circle(s.new_targets, 0.14, _TARGET_SAMPLE_SEED),
        header=("angle_deg", "radius_m"),
    )
    circles = _write_targets(
        run.path("targets", "fig9_circles.csv"),
        [
            (k * 360.0 / s.targets_per_circle, r)
            for r in s.circle_radii_m
            for k in range(s.targets_per_circle)
        ],
        header=("angle_deg", "radius_m"),
    )
    ck = {seed: run.out / f"learning/np-two-rnn-seed{seed}" for seed in s.seeds}

    def search(folder: str, seed: int, targets: Path = inside, **kw) -> dict:
        return _generalize(
            run, folder, checkpoint_dir=ck[seed], targets_file=targets, seed=seed,
            popsize=s.popsize, **kw,
        )  # fmt: skip

    res: dict = {"short": {}, "long": {}, "init": {"idw": {}, "random": {}}, "basis": {}}
    long_it, short_it = s.long_iterations, s.iterations
    for seed in s.seeds:
        res["short"][seed] = search(f"inside-{short_it}it-seed{seed}", seed, iterations=short_it)
        res["long"][seed] = search(
            f"inside-{long_it}it-seed{seed}", seed, iterations=long_it, figures=False
        )
        res["init"]["idw"][seed] = res["short"][seed]
        res["init"]["random"][seed] = search(
            f"inside-random-seed{seed}", seed, iterations=short_it, init="random", figures=False
        )
    first = s.seeds[0]
    fig9 = search(f"circles-seed{first}", first, circles, iterations=short_it)
    for basis in ("all", "A,C,E,G", "B,D,F,H"):
        res["basis"][basis] = search(
            f"basis-{basis.replace(',', '')}-seed{first}", first, iterations=long_it,
            init="mean", basis=basis, figures=False,
        )  # fmt: skip

    def errs(d):
        return np.array([[t["final_error_mm"] for t in r["targets"]] for r in d.values()])

    short, long_ = errs(res["short"]), errs(res["long"])
    curves = {
        k: [np.asarray(r["mean_best_loss_per_iteration"]) for r in v.values()]
        for k, v in res["init"].items()
    }
    plot_loss_per_iteration(
        {"inverse-distance (idw)": curves["idw"], "random": curves["random"]},
        run.path("generalization", "fig10_idw_vs_random.png"),
        title=f"{s.new_targets} new targets, {len(s.seeds)} seeds",
    )
    basis_curves = {
        {
            "all": "8 learned states",
            "A,C,E,G": "4 states: A, C, E, G",
            "B,D,F,H": "4 states: B, D, F, H",
        }[b]: [np.asarray(r["mean_best_loss_per_iteration"])]
        for b, r in res["basis"].items()
    }
    plot_loss_per_iteration(
        basis_curves,
        run.path("generalization", "fig11_latent_bases.png"),
        title=f"{s.new_targets} new targets, mean initialization, seed {first}",
    )
    k5 = min(5, s.iterations)
    idw5 = np.exp(np.mean(np.log(np.asarray(curves["idw"]))[:, :k5], axis=0))
    rnd5 = np.exp(np.mean(np.log(np.asarray(curves["random"]))[:, :k5], axis=0))
    run.results["generalization"] = {
        "n_targets": s.new_targets,
        "target_sample_seed": _TARGET_SAMPLE_SEED,
        "iterations": s.iterations,
        "long_iterations": s.long_iterations,
        "popsize": s.popsize,
        "short_mean_error_mm": float(short.mean()),
        "short_std_error_mm": float(short.std()),
        "short_mean_error_mm_per_seed": short.mean(1).tolist(),
        "long_mean_error_mm": float(long_.mean()),
        "long_std_error_mm": float(long_.std()),
        "long_mean_error_mm_per_seed": long_.mean(1).tolist(),
        "search_wall_time_s": [r["wall_time_s"] for r in res["short"].values()],
        "rollouts": [r["rollouts"] for r in res["short"].values()],
        "explained_variance": [r["latent"]["explained_variance"] for r in res["short"].values()],
        "relative_reconstruction_error": [
            float(np.mean(r["latent"]["relative_reconstruction_error"]))
            for r in res["short"].values()
        ],
        "reconstructed_error_mm": [
            float(np.mean(r["latent"]["reconstructed_error_mm"])) for r in res["short"].values()
        ],
        "idw_mean_loss_first_iterations": idw5.tolist(),
        "random_mean_loss_first_iterations": rnd5.tolist(),
        "idw_faster": bool(np.all(idw5 < rnd5)),
        "basis_mean_error_mm": {b: r["mean_error_mm"] for b, r in res["basis"].items()},
        "circles_mean_error_mm": fig9["mean_error_mm"],
    }


def _step_fault(run: _Run) -> None:
    from .analysis.fault_tolerance import GRAMIANS, RESULTS, fault_tolerance

    s = run.settings
    summary = {}
    for gramian in GRAMIANS:  # the paper's, then the one linearized along the reaches
        name = "fault-tolerance" if gramian == "linearized" else f"fault-tolerance-{gramian}"
        d = run.out / name
        if (d / RESULTS).exists():
            r = json.loads((d / RESULTS).read_text())
        else:
            r = fault_tolerance(
                run.out / f"learning/np-two-rnn-seed{s.seeds[0]}",
                d,
                norms=s.fault_norms,
                n_targets=s.fault_targets,
                gramian=gramian,
                device=run.device,
            )
        rhos = {k: v["rho"] for k, v in r["spearman"].items()}
        summary[gramian] = {
            "training_seed": r["training_seed"],
            "spearman_rho": rhos,
            "grows_with_norm": r["grows_with_norm"],
            "mean_deviation_mm": r["mean_deviation_mm"],
            "falls_with_set": bool(all(v <= -0.8 for v in rhos.values())),
        }
    run.results["fault_tolerance"] = summary


def _step_floor(run: _Run) -> None:
    from .floor import run_exec_floor

    s = run.settings
    out = {}
    jobs = [("table2", s.seeds[0])] + [("default", seed) for seed in s.seeds]
    for init, seed in jobs:
        p = run.path("floor", f"{init}-seed{seed}.json")
        if p.exists():
            r = json.loads(p.read_text())
        else:
            run.log(f"  floor: {init}, seed {seed}")
            r = run_exec_floor(seed, p, init, iterations=s.floor_iterations)
        out[f"{init}-seed{seed}"] = {
            "init": init,
            "seed": seed,
            "mean_error_mm": r["mean_error_mm"],
            "final_error_mm": r["final_error_mm"],
            "wall_time_s": r["wall_time_s"],
        }
    run.results["floor"] = out


STEPS: tuple[tuple[str, Callable[[_Run], None]], ...] = (
    ("motion learning (Figs. 4-5)", _step_learning),
    ("untrained targets on the circle (Fig. 6)", _step_fig6),
    ("rapid generalization (Figs. 8-11)", _step_generalization),
    ("fault tolerance (Fig. 12)", _step_fault),
    ("execution-network floor", _step_floor),
    ("one RNN against two (Fig. 7)", _step_compare),
    ("BPTT against node perturbation", _step_bptt),
)
"""The steps in the order they run: the comparisons' training runs go last, so that with worker
processes they train while the main process runs the analyses of the main runs."""

_FIGURES = {
    "learning/np-two-rnn-seed{s}/fig4_learning.png": "fig4_learning_seed{s}.png",
    "learning/np-two-rnn-seed{s}/fig5_potentials.png": "fig5_potentials_seed{s}.png",
    "fig6/fig6_seed{s}.png": "fig6_untrained_targets_seed{s}.png",
    "compare/one-rnn-seed{s}/fig4_learning.png": "fig7b_one_rnn_reaches_seed{s}.png",
    "compare/fig7_one_vs_two_rnn.png": "fig7_one_vs_two_rnn.png",
    "bptt/bptt_vs_node_perturbation.png": "bptt_vs_node_perturbation.png",
    "generalization/inside-{it}it-seed{s}/fig8_trajectories.png": "fig8_new_targets_seed{s}.png",
    "generalization/circles-seed{s}/fig9_latent.png": "fig9_latent_coordinates.png",
    "generalization/fig10_idw_vs_random.png": "fig10_idw_vs_random.png",
    "generalization/fig11_latent_bases.png": "fig11_latent_bases.png",
    "fault-tolerance/fig12_fault_tolerance.png": "fig12_fault_tolerance.png",
    "fault-tolerance-trajectory/fig12_fault_tolerance.png": "fig12_fault_tolerance_trajectory.png",
}


def _collect_figures(run: _Run) -> list[str]:
    s = run.settings
    dest = run.out / "figures"
    dest.mkdir(exist_ok=True)
    written = []
    for src, name in _FIGURES.items():
        for seed in s.seeds:
            p = run.out / src.format(s=seed, it=s.iterations)
            if p.exists():
                target = dest / name.format(s=seed)
                shutil.copyfile(p, target)
                written.append(target.name)
    return sorted(set(written))


# ---------------------------------------------------------------------------- summary
def _pm(mean: float, std: float) -> str:
    return f"{mean:.2f} +- {std:.2f} mm"


def _rows(r: dict, s: ReproduceSettings) -> list[dict]:
    L, G, C, F = r["learning"], r["generalization"], r["compare"], r["fault_tolerance"]
    seeds = ", ".join(map(str, s.seeds))
    per_seed = ", ".join(f"{e:.2f}" for e in L["mean_error_mm_per_seed"])
    rows = [
        {
            "experiment": "Motion learning, 8 targets (Fig. 4)",
            "paper": "1.60 +- 0.83 mm",
            "measured": f"{_pm(L['mean_error_mm'], L['std_error_mm'])} (per seed {per_seed})",
            "setting": f"seeds {seeds}; episodes {', '.join(map(str, L['episodes']))}; wall "
            + ", ".join(f"{t:.0f} s" for t in L["wall_time_s"]),
            "meets": all(e <= 1.60 for e in L["mean_error_mm_per_seed"]),
        },
        {
            "experiment": f"Untrained targets on the circle, {r['fig6']['n_targets']} (Fig. 6)",
            "paper": "reached (no number given)",
            "measured": _pm(r["fig6"]["mean_error_mm"], r["fig6"]["std_error_mm"]),
            "setting": f"seeds {seeds}",
            "meets": None,
        },
        {
            "experiment": "Two RNNs learn faster than one (Fig. 7)",
            "paper": "two RNNs faster, lower final error",
            "measured": "mean loss at 25/50/100% of the budget: two "
            + "/".join(f"{v:.2e}" for v in C["mean_loss_at_fraction"]["two RNNs"])
            + ", one "
            + "/".join(f"{v:.2e}" for v in C["mean_loss_at_fraction"]["one RNN"])
            + " m^2",
            "setting": f"seeds {seeds}; {C['episodes']} episodes per run",
            "meets": C["two_faster"],
        },
        {
            "experiment": f"Rapid generalization, {G['n_targets']} new targets, "
            f"{G['iterations']} iterations (Fig. 8)",
            "paper": "0.75 +- 0.67 mm",
            "measured": _pm(G["short_mean_error_mm"], G["short_std_error_mm"]),
            "setting": f"training seeds {seeds}; lambda {G['popsize']}; search "
            + ", ".join(f"{t:.1f} s" for t in G["search_wall_time_s"]),
            "meets": G["short_mean_error_mm"] <= 0.75,
        },
        {
            "experiment": f"Rapid generalization after {G['long_iterations']} iterations",
            "paper": "(below 1 mm, Fig. 11)",
            "measured": _pm(G["long_mean_error_mm"], G["long_std_error_mm"]),
            "setting": f"training seeds {seeds}",
            "meets": G["long_mean_error_mm"] < 1.0,
        },
    ]
    bases = (("all", "8"), ("A,C,E,G", "4 (A, C, E, G)"), ("B,D,F,H", "4 (B, D, F, H)"))
    for basis, label in bases:
        e = G["basis_mean_error_mm"][basis]
        rows.append(
            {
                "experiment": f"Latent space of {label} learned states, {G['long_iterations']} "
                "iterations (Fig. 11)",
                "paper": "below 1 mm",
                "measured": f"{e:.2f} mm",
                "setting": f"training seed {s.seeds[0]}; mean initialization",
                "meets": e < 1.0,
            }
        )
    rows += [
        {
            "experiment": "Inverse-distance faster than random initialization (Fig. 10)",
            "paper": "idw lower loss in the first iterations",
            "measured": "mean best loss, iterations 1-5: idw "
            + "/".join(f"{v:.1e}" for v in G["idw_mean_loss_first_iterations"])
            + ", random "
            + "/".join(f"{v:.1e}" for v in G["random_mean_loss_first_iterations"])
            + " m^2",
            "setting": f"training and search seeds {seeds}",
            "meets": G["idw_faster"],
        },
    ] + [
        {
            "experiment": "Fault tolerance: deviation falls with the eigenvector set (Fig. 12), "
            + label,
            "paper": "falls with the set index, grows with the noise",
            "measured": "Spearman rho per norm "
            + ", ".join(f"{k}: {v:.2f}" for k, v in F[g]["spearman_rho"].items())
            + f"; grows with norm: {'yes' if F[g]['grows_with_norm'] else 'no'}",
            "setting": f"training seed {F[g]['training_seed']}",
            "meets": F[g]["falls_with_set"] and F[g]["grows_with_norm"],
        }
        for g, label in (
            ("linearized", "paper's Gramian (slope 0.8)"),
            ("trajectory", "Gramian linearized along the reaches"),
        )
    ]
    B = r["bptt"]
    rows.append(
        {
            "experiment": "BPTT against node perturbation (final mean error)",
            "paper": "(not in the paper)",
            "measured": "BPTT "
            + ", ".join(f"{m['mean_error_mm']:.2f}" for m in B["BPTT"])
            + " mm; node perturbation "
            + ", ".join(f"{m['mean_error_mm']:.2f}" for m in B["node perturbation"])
            + " mm",
            "setting": "BPTT "
            + ", ".join(f"{m['episodes']} ep / {m['wall_time_s']:.0f} s" for m in B["BPTT"]),
            "meets": None,
        }
    )
    fl = r["floor"]
    rows.append(
        {
            "experiment": "Execution-network floor (optimized x_e(0))",
            "paper": "(not in the paper)",
            "measured": "; ".join(f"{k}: {v['mean_error_mm']:.4f} mm" for k, v in fl.items()),
            "setting": "Levenberg-Marquardt on x_e(0), 8 targets",
            "meets": None,
        }
    )
    return rows


def _markdown(rows: list[dict], summary: dict) -> str:
    mark = {True: "yes", False: "**no**", None: "-"}
    lines = [
        "# neuromotor reproduction of Wang, Chen & Qiao (2022), Section IV",
        "",
        f"Settings: {'quick' if summary['quick'] else 'full'} run; torch {summary['torch']}, "
        f"{summary['torch_threads']} threads, {summary['device']}, {summary['machine']}; "
        f"total wall time {summary['wall_time_s']:.0f} s.",
        "",
        "| experiment | paper | measured | setting | meets the paper |",
        "|---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(
            f"| {row['experiment']} | {row['paper']} | {row['measured']} | {row['setting']} | "
            f"{mark[row['meets']]} |"
        )
    lines += [
        "",
        "Errors are final hand-to-target distances, mean +- std over targets and seeds.",
        "Figures: `figures/`. Step timings (s): "
        + ", ".join(f"{k} {v:.0f}" for k, v in summary["step_wall_time_s"].items()),
        "",
    ]
    return "\n".join(lines)


def reproduce(
    out_dir: str | Path,
    settings: ReproduceSettings | None = None,
    *,
    quick: bool = False,
    device: str | torch.device | None = None,
    workers: int | None = None,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> dict:
    """Run every experiment of Section IV into ``out_dir``; returns the summary dict.

    Args:
        out_dir: the run directory (created; an existing one is continued).
        settings: what to run (default ``ReproduceSettings()``, or ``.quick()`` with ``quick``).
        quick: the reduced CI run (ignored when ``settings`` is given).
        device: torch device of the rollouts and training (None: CPU); the execution-network
            floor, the Gramian and the CMA-ES bookkeeping stay on the CPU.
        workers: training runs in parallel worker processes, one torch thread each (None: the
            number of CPUs, at most 2, on the CPU; 1 on a GPU). The results do not depend on it:
            every run, in a worker or not, uses one thread.
        progress: progress bars of the training runs.
        log: where step messages go.

    Raises:
        ValueError: ``out_dir`` holds a run with other settings.
    """
    if settings is None:
        settings = ReproduceSettings.quick() if quick else ReproduceSettings()
    if not isinstance(settings, ReproduceSettings):
        raise ValueError(f"settings must be ReproduceSettings, got {type(settings).__name__}")
    device = torch.device("cpu") if device is None else torch.device(device)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stored = out / SETTINGS
    sd = {**settings.to_dict(), "quick": settings == ReproduceSettings.quick()}
    if stored.exists():
        old = json.loads(stored.read_text())
        if old != sd:
            diff = sorted(k for k in set(old) | set(sd) if old.get(k) != sd.get(k))
            raise ValueError(
                f"{str(out)!r} holds a reproduction with other settings ({', '.join(diff)}); "
                "use another directory"
            )
    else:
        stored.write_text(json.dumps(sd, indent=1))
    if workers is None:
        workers = 1 if device.type != "cpu" else min(2, _cpu_count())
    _check_int("workers", workers, 1)
    run = _Run(out, settings, log, progress, device)
    torch.set_num_threads(1)  # as in the workers: the same numbers however many there are
    t0 = time.perf_counter()
    timings = {}
    pool = None
    if workers > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        from .training import METRICS

        pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))
        todo = [(f, c) for f, c in _training_jobs(settings) if not (out / f / METRICS).exists()]
        for k, (folder, config) in enumerate(todo):
            run.futures[folder] = pool.submit(
                _train_job,
                str(out / folder),
                config.to_dict(),
                str(device),
                progress,
                k % workers,
            )
    try:
        for i, (name, fn) in enumerate(STEPS, 1):
            log(f"[{i}/{len(STEPS)}] {name}")
            ts = time.perf_counter()
            fn(run)
            timings[name] = time.perf_counter() - ts
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
    figures = _collect_figures(run)
    summary = {
        "quick": sd["quick"],
        "settings": settings.to_dict(),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "device": str(device),
        "workers": workers,
        "machine": f"{platform.machine()}, {platform.system()}, {_cpu_count()} CPUs",
        "wall_time_s": time.perf_counter() - t0,
        "step_wall_time_s": timings,
        "results": run.results,
        "figures": figures,
    }
    summary["rows"] = _rows(run.results, settings)
    (out / SUMMARY_JSON).write_text(json.dumps(summary, indent=1))
    (out / SUMMARY_MD).write_text(_markdown(summary["rows"], summary))
    log(f"wrote {out / SUMMARY_MD}")
    return summary


def _cpu_count() -> int:
    return os.cpu_count() or 1
