"""``neuromotor reproduce``: every experiment of the paper's Section IV, one command.

``reproduce(out_dir, settings)`` runs the experiments of ``neuromotor.experiments`` in order,
each in its own folder of ``out_dir`` (``EXPERIMENTS``: motion learning, Figs. 4-5; the
untrained targets, Fig. 6; rapid generalization, Figs. 8-11; fault tolerance, Fig. 12; the
execution network's floor; one RNN against two, Fig. 7; BPTT against node perturbation), then
writes ``summary.json`` and ``summary.md`` (each headline number of the paper beside ours) and
``figures/`` (a copy of every figure under the paper's numbering).

Settings: ``ReproduceSettings`` holds the seeds, whether the plant is compiled, and one
settings object per experiment under the experiment's name (``settings.generalization.
iterations``); ``override(settings, ["generalization.iterations=20"])`` changes any of them.

Executors: the training runs of every experiment (``jobs``) are submitted first, to worker
processes on this machine (``executor="local"``, the default) or to Ray tasks
(``executor="ray"``, on a local Ray instance or the cluster at ``address``; the ``cluster``
extra), while the main process runs the analyses as their runs finish (``neuromotor.executors``).

Reruns: a finished step leaves its result file (``metrics.json`` / ``results.json``) and is
skipped on the next call with the same settings; an interrupted training resumes from its
checkpoint (the settings are stored in ``settings.json`` and must match). So an interrupted
``reproduce`` called again loses at most the update in progress.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import torch

from .config import encode, register
from .devices import resolve_device
from .executors import EXECUTORS, LocalExecutor, RayExecutor, require_ray
from .experiments import EXPERIMENTS
from .experiments import execution_floor as _floor
from .experiments import fault_tolerance as _fault
from .experiments import generalization as _generalization
from .experiments import human_like as _human
from .experiments import learner_comparison as _bptt
from .experiments import motion_learning as _learning
from .experiments import network_comparison as _compare
from .experiments import untrained_targets as _untrained
from .experiments._context import Context, Row, check_int

__all__ = ["ReproduceSettings", "reproduce", "summary_markdown", "SUMMARY_JSON", "SUMMARY_MD"]

SUMMARY_JSON = "summary.json"
SUMMARY_MD = "summary.md"
SETTINGS = "settings.json"

for _m in EXPERIMENTS:
    register(_m.Settings)


@register
@dataclass(frozen=True)
class ReproduceSettings:
    """What ``reproduce`` runs; the defaults are the full reproduction (``quick()``: CI-sized).

    Attributes:
        seeds: training seeds (each seeds its execution network, preparation network and noise).
        compile_plant: ``torch.compile`` the plant in the training runs.
        learning: the main runs (``experiments.motion_learning.Settings``).
        untrained_targets: Fig. 6 (``experiments.untrained_targets.Settings``).
        generalization: Figs. 8-11 (``experiments.generalization.Settings``).
        fault_tolerance: Fig. 12 (``experiments.fault_tolerance.Settings``).
        floor: the execution network's floor (``experiments.execution_floor.Settings``).
        compare: Fig. 7 (``experiments.network_comparison.Settings``).
        bptt: BPTT against node perturbation (``experiments.learner_comparison.Settings``).
        human_like: human-like reaches (``experiments.human_like.Settings``).
    """

    seeds: tuple[int, ...] = (0, 1, 2)
    compile_plant: bool = True
    learning: _learning.Settings = field(default_factory=_learning.Settings)
    untrained_targets: _untrained.Settings = field(default_factory=_untrained.Settings)
    generalization: _generalization.Settings = field(default_factory=_generalization.Settings)
    fault_tolerance: _fault.Settings = field(default_factory=_fault.Settings)
    floor: _floor.Settings = field(default_factory=_floor.Settings)
    compare: _compare.Settings = field(default_factory=_compare.Settings)
    bptt: _bptt.Settings = field(default_factory=_bptt.Settings)
    human_like: _human.Settings = field(default_factory=_human.Settings)

    def __post_init__(self) -> None:
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"seeds must be distinct non-negative integers, got {self.seeds!r}")
        for s in self.seeds:
            check_int("seed", s, 0)
        if not isinstance(self.compile_plant, bool):
            raise ValueError(f"compile_plant must be a bool, got {self.compile_plant!r}")
        for m in EXPERIMENTS:
            if not isinstance(getattr(self, m.NAME), m.Settings):
                raise ValueError(f"{m.NAME} must be a {m.__name__}.Settings")

    @classmethod
    def quick(cls) -> ReproduceSettings:
        """A reduced run (one seed, small budgets, no compiling) exercising every step in minutes.

        Its numbers show that the pipeline runs, not the paper's results.
        """
        return cls(
            seeds=(0,),
            compile_plant=False,
            **{m.NAME: m.Settings.quick() for m in EXPERIMENTS},
        )

    def to_dict(self) -> dict:
        return encode(self)


# ---------------------------------------------------------------------------- summary
def _figures(ctx: Context) -> list[dict]:
    """Copy every figure under ``figures/``; returns them in the paper's order, with captions."""
    dest = ctx.out / "figures"
    dest.mkdir(exist_ok=True)
    written = {}
    for m in EXPERIMENTS:
        for f in m.FIGURES:
            for seed in ctx.seeds:
                fields = {"s": seed, "it": ctx.settings.generalization.iterations}
                p = ctx.out / f.source.format(**fields)
                if p.exists():
                    name = f.name.format(**fields)
                    shutil.copyfile(p, dest / name)
                    caption = f.caption + (f" Seed {seed}." if "{s}" in f.name else "")
                    written[name] = {"name": name, "caption": caption, "order": f.order}
    return sorted(written.values(), key=lambda d: (d["order"], d["name"]))


def summary_markdown(rows: list[dict], summary: dict) -> str:
    """The summary table of a reproduction as markdown."""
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
        "Errors are final hand-to-target distances, mean +- std over targets and seeds. A "
        "'yes' needs every seed to meet the mark.",
        "Figures: `figures/`. Step timings (s): "
        + ", ".join(f"{k} {v:.0f}" for k, v in summary["step_wall_time_s"].items()),
        "",
    ]
    return "\n".join(lines)


def _rows(ctx: Context) -> list[dict]:
    rows: list[Row] = []
    for m in EXPERIMENTS:
        if m.NAME in ctx.results:
            rows += m.rows(ctx.results, ctx)
    return [r.as_dict() for r in rows]


# ---------------------------------------------------------------------------- the run
def reproduce(
    out_dir: str | Path,
    settings: ReproduceSettings | None = None,
    *,
    quick: bool = False,
    device: str | torch.device | None = None,
    workers: int | None = None,
    executor="local",
    address: str | None = None,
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
        workers: with the local executor, training runs in parallel worker processes, one
            torch thread each (None: the number of CPUs, at most 2, on the CPU; 1 on a GPU,
            where the runs train one after another in this process). The results do not depend
            on it: every run, in a worker or not, uses one thread.
        executor: ``"local"`` (worker processes, above), ``"ray"`` (one Ray task per training
            run: a local Ray instance sized to the machine, or the cluster at ``address``) or an
            executor object (``submit(folder, config) -> Future`` and ``shutdown(cancel)``, as
            in ``neuromotor.executors``).
        address: the Ray cluster of ``executor="ray"`` (None: a local instance).
        progress: progress bars of the training runs.
        log: where step messages go.

    Raises:
        ValueError: ``out_dir`` holds a run with other settings; a bad device, executor or
            executor option.
        ImportError: ``executor="ray"`` without Ray installed (the message names the extra).
    """
    if settings is None:
        settings = ReproduceSettings.quick() if quick else ReproduceSettings()
    if not isinstance(settings, ReproduceSettings):
        raise ValueError(f"settings must be ReproduceSettings, got {type(settings).__name__}")
    device = resolve_device(device)
    _check_executor(executor, workers, address)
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
    ctx = Context(out, settings, log, progress, device)
    torch.set_num_threads(1)  # as in the workers: the same numbers however many there are
    t0 = time.perf_counter()
    timings = {}
    pool = _executor(executor, workers, address, device, progress)
    if pool is not None:
        from .training import METRICS

        log(f"training runs: {pool.describe()}")
        for m in EXPERIMENTS:
            for folder, config in m.jobs(ctx):
                if not (out / folder / METRICS).exists():
                    ctx.futures[folder] = pool.submit(out / folder, config)
    try:
        for i, m in enumerate(EXPERIMENTS, 1):
            log(f"[{i}/{len(EXPERIMENTS)}] {m.TITLE}")
            ts = time.perf_counter()
            # as JSON holds it (string keys, lists): a rerun that reads it back sees the same
            ctx.results[m.NAME] = json.loads(json.dumps(m.run(ctx)))
            timings[m.TITLE] = time.perf_counter() - ts
    finally:
        if pool is not None:
            pool.shutdown(cancel=True)
    figures = _figures(ctx)
    summary = {
        "quick": sd["quick"],
        "settings": settings.to_dict(),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "device": str(device),
        "workers": 1 if pool is None else pool.workers,
        "executor": "this process" if pool is None else pool.describe(),
        "machine": f"{platform.machine()}, {platform.system()}, {_cpu_count()} CPUs",
        "wall_time_s": time.perf_counter() - t0,
        "step_wall_time_s": timings,
        "results": ctx.results,
        "figures": [f["name"] for f in figures],
        "figure_captions": {f["name"]: f["caption"] for f in figures},
    }
    summary["rows"] = _rows(ctx)
    (out / SUMMARY_JSON).write_text(json.dumps(summary, indent=1))
    (out / SUMMARY_MD).write_text(summary_markdown(summary["rows"], summary))
    log(f"wrote {out / SUMMARY_MD}")
    return summary


def _check_executor(executor, workers, address) -> None:
    if isinstance(executor, str):
        if executor not in EXECUTORS:
            raise ValueError(f"executor must be one of {EXECUTORS}, got {executor!r}")
        if executor == "ray":
            if workers is not None:
                raise ValueError("workers is for the local executor; Ray sizes itself")
            require_ray()
        elif address is not None:
            raise ValueError("address is for executor='ray', not the local worker processes")
    elif not callable(getattr(executor, "submit", None)):
        raise ValueError(f"executor must be a name in {EXECUTORS} or an executor object")
    if workers is not None:
        check_int("workers", workers, 1)


def _executor(executor, workers, address, device, progress):
    """The executor of the training runs (None: they train in this process, one by one)."""
    if not isinstance(executor, str):
        return executor
    if executor == "ray":
        return RayExecutor(device, address)
    if workers is None:
        workers = 1 if device.type != "cpu" else min(2, _cpu_count())
    return LocalExecutor(workers, device, progress) if workers > 1 else None


def _cpu_count() -> int:
    return os.cpu_count() or 1
