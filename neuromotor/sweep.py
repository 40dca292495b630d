"""``neuromotor sweep``: one training run per combination of seeds and settings.

A sweep is a base ``TrainingConfig`` (the defaults changed by ``--set KEY=VALUE``), a list of
seeds and a grid: axes ``KEY=V1,V2,...`` over configuration keys (the dotted keys of
``neuromotor.config.override``). It trains one run per element of the Cartesian product of the
seeds and every axis, by default in local worker processes
(`neuromotor.executors.LocalExecutor`, no Ray needed) or, with ``executor="ray"``, each as a Ray
task (`neuromotor.executors.RayExecutor`: a local Ray instance sized to the machine, or an
existing cluster).

``sweep(out_dir, base, seeds, grid)`` first builds and checks every run's configuration (a bad
key or value raises ``ValueError`` naming it before anything is written or started), then
trains the runs that are not finished into ``out_dir/<run>/`` (each a normal run directory:
checkpoint, metrics, figures) and writes:

- ``sweep.csv`` and ``sweep.md``: one row per run with the varied keys, its status, the final
  mean error over the targets, the episodes, and the episodes and wall time to the first
  noise-free evaluation at or below 1 mm (empty when never reached); ``sweep.md`` adds the mean
  over seeds of each grid point;
- ``sweep_final_error.png``: final error against each varied key;
- ``sweep.json``: the sweep's definition and the rows.

Reruns: a run with ``metrics.json`` is finished and reused, one with only a checkpoint resumes,
so interrupting a sweep (Ctrl-C: every running training writes its checkpoint after its current
update) and running the same command again loses at most one update per run. A run that fails
is reported in the tables with its error, the others go on; the next call retries it. A folder
holding a run of another configuration is refused before any work starts.
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import math
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from .config import override, parse_assignment

__all__ = [
    "GridAxis",
    "SweepRun",
    "parse_grid",
    "parse_seeds",
    "plan",
    "sweep",
    "SWEEP_CSV",
    "SWEEP_MD",
    "SWEEP_JSON",
    "SWEEP_FIGURE",
]

SWEEP_CSV = "sweep.csv"
SWEEP_MD = "sweep.md"
SWEEP_JSON = "sweep.json"
SWEEP_FIGURE = "sweep_final_error.png"
_MAX_SEEDS = 100_000


@dataclass(frozen=True)
class GridAxis:
    """One axis of the grid: a configuration key and the values it takes.

    Attributes:
        key: dotted configuration key (``learner.step.lr``).
        values: the values as text, each read as by ``--set`` (JSON where it parses).
    """

    key: str
    values: tuple[str, ...]


@dataclass(frozen=True)
class SweepRun:
    """One run of a sweep.

    Attributes:
        name: its folder under the sweep directory (``learner.step.lr=0.001,seed=0``).
        values: varied key -> value (canonical text), the grid's keys then ``seed``.
        config: its ``TrainingConfig``.
    """

    name: str
    values: dict
    config: object


# ---------------------------------------------------------------------------- parsing
def parse_seeds(text: str) -> tuple[int, ...]:
    """``"0-9"``, ``"3"``, ``"0,2,5"`` or ``"0-3,10-12"`` -> the seeds, in the order given.

    Raises:
        ValueError: not integers >= 0, a range running backwards, a repeated seed.
    """
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"seeds must look like 0-9 or 0,2,5, got {text!r}")
    seeds: list[int] = []
    for part in text.split(","):
        m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if not m:
            raise ValueError(
                f"seeds must be integers >= 0 and ranges like 0-9, got {part.strip()!r} in {text!r}"
            )
        lo = int(m.group(1))
        hi = lo if m.group(2) is None else int(m.group(2))
        if hi < lo:
            raise ValueError(f"seed range {part.strip()!r} runs backwards; write {hi}-{lo}")
        if hi - lo >= _MAX_SEEDS:
            raise ValueError(f"seed range {part.strip()!r} holds more than {_MAX_SEEDS} seeds")
        seeds += range(lo, hi + 1)
    repeated = sorted({s for s in seeds if seeds.count(s) > 1})
    if repeated:
        raise ValueError(f"seeds {repeated} appear twice in {text!r}")
    return tuple(seeds)


def _split_values(text: str) -> list[str]:
    """Split at the commas outside brackets and quotes (``[0.8,1.5],[0.9,1.6]`` -> 2 values)."""
    parts, depth, quote, start = [], 0, False, 0
    for i, ch in enumerate(text):
        if ch == '"' and (i == 0 or text[i - 1] != "\\"):
            quote = not quote
        elif not quote and ch in "[{":
            depth += 1
        elif not quote and ch in "]}":
            depth -= 1
        elif not quote and depth == 0 and ch == ",":
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return [p.strip() for p in parts]


def parse_grid(text: str) -> GridAxis:
    """``"learner.step.lr=1e-3,3e-3"`` -> ``GridAxis("learner.step.lr", ("1e-3", "3e-3"))``.

    Values are separated by commas outside brackets, so list values stay whole
    (``task.start_posture_rad=[0.8,1.5],[0.9,1.6]``).

    Raises:
        ValueError: no ``=`` or no key, an empty value, or a value given twice.
    """
    key, rest = parse_assignment(text)
    values = _split_values(rest)
    if not rest or any(not v for v in values):
        raise ValueError(f"--grid {text!r}: expected KEY=V1,V2,... with no empty value")
    canon = [_canonical(v) for v in values]
    twice = sorted({c for c in canon if canon.count(c) > 1})
    if twice:
        raise ValueError(f"--grid {key}: value(s) {twice} given twice")
    return GridAxis(key, tuple(values))


def _canonical(text: str) -> str:
    """The value as JSON (``1e-3`` -> ``0.001``), or the text itself when it is not JSON."""
    try:
        return json.dumps(json.loads(text), separators=(",", ":"))
    except json.JSONDecodeError:
        return text


_SAFE = re.compile(r"[^A-Za-z0-9._+=,-]")


def _run_name(values: dict) -> str:
    raw = ",".join(f"{k}={v}" for k, v in values.items())
    safe = _SAFE.sub("_", raw.replace('"', ""))
    if safe != raw or len(safe) > 120:  # lossy or long: a hash of the exact values keeps it unique
        digest = hashlib.sha1(raw.encode()).hexdigest()[:8]
        safe = safe[:100] + "-" + digest
    return safe


# ---------------------------------------------------------------------------- the plan
def plan(base, seeds: Sequence[int], grid: Sequence[GridAxis] = ()) -> list[SweepRun]:
    """Every run of the sweep, each configuration built and checked.

    Args:
        base: the ``TrainingConfig`` that every run starts from.
        seeds: the seeds (``parse_seeds``).
        grid: the axes (``parse_grid``); the runs are their Cartesian product with the seeds
            (seed varying fastest).

    Returns:
        the runs, in order.

    Raises:
        ValueError: a key repeated or naming ``seed`` (give ``seeds``), an unknown key, a value
            the configuration refuses (the message names the key and the run), a task the plant
            cannot reach, or two runs with the same configuration.
    """
    from .plant.kinematics import HandKinematics
    from .training import TrainingConfig

    if not isinstance(base, TrainingConfig):
        raise ValueError(f"base must be a TrainingConfig, got {type(base).__name__}")
    if not seeds:
        raise ValueError("a sweep needs at least one seed")
    keys = [a.key for a in grid]
    for k in keys:
        if k == "seed":
            raise ValueError("--grid seed=...: give the seeds with --seeds")
        if keys.count(k) > 1:
            raise ValueError(f"--grid {k} is given twice; list all its values in one --grid")
    kinematics = HandKinematics()
    runs, seen = [], {}
    for point in itertools.product(*(a.values for a in grid)):
        for seed in seeds:
            assignments = [f"{k}={v}" for k, v in zip(keys, point, strict=True)]
            values = {k: _canonical(v) for k, v in zip(keys, point, strict=True)}
            values["seed"] = str(seed)
            where = ", ".join(f"{k}={v}" for k, v in values.items())
            try:
                config = override(base, [*assignments, f"seed={seed}"])
                config.task.bind(kinematics)
            except ValueError as exc:
                raise ValueError(f"run {where}: {exc}") from None
            fingerprint = json.dumps(config.to_dict(), sort_keys=True)
            if fingerprint in seen:
                raise ValueError(
                    f"runs {seen[fingerprint]} and {where} have the same configuration"
                )
            seen[fingerprint] = where
            runs.append(SweepRun(_run_name(values), values, config))
    return runs


def _stored_config(folder: Path):
    """The configuration stored in a run folder (metrics or checkpoint), or None."""
    from .training import CHECKPOINT, METRICS, load_checkpoint

    if (folder / METRICS).is_file():
        try:
            return json.loads((folder / METRICS).read_text())["config"]
        except (json.JSONDecodeError, KeyError, TypeError):
            return None
    if (folder / CHECKPOINT).is_file():
        try:
            return load_checkpoint(folder)[0].to_dict()
        except ValueError:
            return None  # a corrupt checkpoint: the run fails and says so
    return None


def _flat(d, prefix: str = "") -> dict:
    if isinstance(d, dict):
        out = {}
        for k, v in d.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    return {prefix.rstrip("."): d}


def _check_existing(out: Path, runs: list[SweepRun]) -> None:
    for r in runs:
        stored = _stored_config(out / r.name)
        if stored is None:
            continue
        a, b = _flat(stored), _flat(r.config.to_dict())
        diff = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
        if diff:
            shown = "; ".join(f"{k}: stored {a.get(k)!r}, now {b.get(k)!r}" for k in diff[:3])
            raise ValueError(
                f"{str(out / r.name)!r} holds a run of another configuration ({shown}); use "
                "another --out"
            )


# ---------------------------------------------------------------------------- the run
def sweep(
    out_dir: str | Path,
    base,
    seeds: Sequence[int],
    grid: Sequence[GridAxis] = (),
    *,
    executor: str = "local",
    address: str | None = None,
    device=None,
    gpus_per_run: float | None = None,
    workers: int | None = None,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> dict:
    """Train every run of the sweep into ``out_dir`` and write its tables and figure.

    Args:
        out_dir: the sweep directory (created; an existing one is continued).
        base: the ``TrainingConfig`` every run starts from.
        seeds: the seeds.
        grid: the axes (``parse_grid``).
        executor: ``"local"`` (``workers`` processes here, no Ray needed; the default) or
            ``"ray"`` (one Ray task per run).
        address: Ray cluster address (None: a local Ray instance sized to the machine).
        device: torch device of the runs (None: CPU; ``"cuda"``: a GPU per run under Ray).
        gpus_per_run: with ``cuda`` under Ray, the share of a GPU each run asks for (default 1).
        workers: local processes (default: the CPU count; 1 on a GPU).
        progress: a progress bar over the runs.
        log: where one line per finished run goes.

    Returns:
        dict with ``runs`` (the rows of ``sweep.csv``), ``varied`` (the varied keys),
        ``failed`` and ``finished`` (counts) and ``wall_time_s``.

    Raises:
        ValueError: a bad configuration, device or option, or a folder holding another run;
            raised before anything is written.
        ImportError: ``executor="ray"`` without Ray (the message names the extra).
        KeyboardInterrupt: after Ctrl-C, once the running trainings wrote their checkpoints
            and the tables were written.
    """
    from .devices import resolve_device
    from .executors import (
        EXECUTORS,
        describe_error,
        make_executor,
        ray_task_resources,
        require_ray,
    )
    from .training import METRICS

    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, got {executor!r}")
    if executor == "local":
        device = resolve_device(device)
        if workers is None and device.type != "cpu":
            workers = 1  # one process on the GPU; more share it
    else:
        import torch

        device = torch.device("cpu") if device is None else torch.device(device)
        if address is None:
            device = resolve_device(device)
    runs = plan(base, seeds, grid)
    out = Path(out_dir)
    _check_existing(out, runs)
    if executor == "ray":
        ray_task_resources(device, gpus_per_run)  # a device index or a bad share: refused now
        require_ray()
    elif gpus_per_run is not None:
        raise ValueError("gpus_per_run is for the ray executor")
    varied = [*(a.key for a in grid), "seed"]
    t0 = time.perf_counter()
    results: dict[str, dict] = {}
    for r in runs:
        if (out / r.name / METRICS).is_file():
            results[r.name] = {"status": "done", "metrics": _read_metrics(out / r.name)}
    todo = [r for r in runs if r.name not in results]
    log(f"sweep: {len(runs)} runs, {len(runs) - len(todo)} finished before, {len(todo)} to run")
    interrupted = False
    ex = None
    if todo:  # started before anything is written: a cluster that cannot be reached leaves none
        ex = make_executor(
            executor,
            device=device,
            workers=workers,
            address=address,
            gpus_per_run=gpus_per_run,
            progress=False,
        )
        log(f"runs on: {ex.describe()}")
    out.mkdir(parents=True, exist_ok=True)
    if ex is not None:
        try:
            interrupted = _drive(ex, out, todo, results, progress, log, describe_error)
        finally:
            ex.shutdown(cancel=True)
        for r in todo:  # finished while the others were being stopped
            if r.name not in results and (out / r.name / METRICS).is_file():
                results[r.name] = {"status": "done", "metrics": _read_metrics(out / r.name)}
    rows = [_row(r, results.get(r.name)) for r in runs]
    summary = {
        "runs": rows,
        "varied": varied,
        "finished": sum(row["status"] == "done" for row in rows),
        "failed": sum(row["status"] == "failed" for row in rows),
        "wall_time_s": time.perf_counter() - t0,
    }
    _write(out, base, seeds, grid, summary)
    if interrupted:
        raise KeyboardInterrupt
    return summary


def _drive(ex, out: Path, todo, results: dict, progress: bool, log, describe_error) -> bool:
    """Submit every run and collect them as they finish; True when interrupted."""
    from concurrent.futures import FIRST_COMPLETED, wait

    from tqdm import tqdm

    futures = {ex.submit(out / r.name, r.config): r for r in todo}
    bar = tqdm(total=len(todo), unit="run", disable=not progress, desc="sweep")
    pending = set(futures)
    try:
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                r = futures[f]
                exc = f.exception()
                if exc is None:
                    results[r.name] = {"status": "done", "metrics": f.result()}
                    m = results[r.name]["metrics"]
                    line = f"{r.name}: {m['mean_error_mm']:.3f} mm after {m['episodes']} episodes"
                else:
                    results[r.name] = {"status": "failed", "error": describe_error(exc)}
                    line = f"{r.name}: FAILED, {results[r.name]['error']}"
                bar.update(1)
                (bar.write if progress else log)(line)
    except KeyboardInterrupt:
        log("interrupted: the running trainings write their checkpoints; rerun to continue")
        return True
    finally:
        bar.close()
    return False


def _read_metrics(folder: Path) -> dict:
    from .training import METRICS

    return json.loads((folder / METRICS).read_text())


def _to_1mm(m: dict) -> tuple[int | None, float | None]:
    ep = m.get("first_episode_below_mm", {}).get("1")
    if ep is None:
        return None, None
    wall = next((e["wall_time_s"] for e in m.get("eval_curve", []) if e["episode"] == ep), None)
    return ep, wall


def _row(r: SweepRun, result: dict | None) -> dict:
    row = {"run": r.name, **r.values}
    status = "unfinished" if result is None else result["status"]
    row.update(
        status=status,
        final_error_mm=None,
        episodes=None,
        episodes_to_1mm=None,
        wall_time_to_1mm_s=None,
        wall_time_s=None,
        error=result.get("error", "") if result else "",
    )
    if status == "done":
        m = result["metrics"]
        ep, wall = _to_1mm(m)
        row.update(
            final_error_mm=m["mean_error_mm"],
            episodes=m["episodes"],
            episodes_to_1mm=ep,
            wall_time_to_1mm_s=wall,
            wall_time_s=m["wall_time_s"],
        )
    return row


# ---------------------------------------------------------------------------- outputs
def _fmt(v, digits: int = 3) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.{digits}f}" if abs(v) < 1e5 else f"{v:.4g}"
    return str(v)


def _write(out: Path, base, seeds, grid, summary: dict) -> None:
    from .training import TrainingConfig

    rows, varied = summary["runs"], summary["varied"]
    cols = list(rows[0])
    with (out / SWEEP_CSV).open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        w.writerows([{k: "" if v is None else v for k, v in row.items()} for row in rows])
    figure = None
    if any(row["status"] == "done" for row in rows):
        from .plotting.sweep import plot_sweep

        plot_sweep(rows, varied, out / SWEEP_FIGURE)
        figure = SWEEP_FIGURE
    (out / SWEEP_MD).write_text(_markdown(rows, varied, grid, summary, figure))
    default = _flat(TrainingConfig().to_dict())
    changed = {k: v for k, v in _flat(base.to_dict()).items() if default.get(k) != v}
    record = {
        "base_changes": changed,
        "base": base.to_dict(),
        "seeds": list(seeds),
        "grid": {a.key: list(a.values) for a in grid},
        **summary,
    }
    (out / SWEEP_JSON).write_text(json.dumps(record, indent=1))


def _markdown(rows, varied, grid, summary, figure) -> str:
    head = ["run", *varied, "status", "final error (mm)", "episodes", "episodes to 1 mm",
            "wall time to 1 mm (s)", "wall time (s)", "error"]  # fmt: skip
    lines = [
        "# Sweep",
        "",
        f"{len(rows)} runs: {summary['finished']} finished, {summary['failed']} failed, "
        f"{len(rows) - summary['finished'] - summary['failed']} unfinished. Final error: mean "
        "noise-free hand-to-target distance over the targets at the end of the run; 'to 1 mm': "
        "the first noise-free evaluation at or below 1 mm (empty: never reached).",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for row in rows:
        cells = [row["run"], *(row[k] for k in varied), row["status"],
                 _fmt(row["final_error_mm"]), _fmt(row["episodes"]), _fmt(row["episodes_to_1mm"]),
                 _fmt(row["wall_time_to_1mm_s"], 0), _fmt(row["wall_time_s"], 0),
                 row["error"].replace("|", "/")]  # fmt: skip
        lines.append("| " + " | ".join(str(c) for c in cells) + " |")
    if grid:
        lines += ["", "## Over seeds, per grid point", ""]
        keys = [a.key for a in grid]
        lines += [
            "| "
            + " | ".join(
                [*keys, "runs", "final error (mm)", "reached 1 mm", "median episodes to 1 mm"]
            )
            + " |",  # fmt: skip
            "|" + "---|" * (len(keys) + 4),
        ]
        groups: dict[tuple, list] = {}
        for row in rows:
            groups.setdefault(tuple(row[k] for k in keys), []).append(row)
        for point, members in groups.items():
            errs = [r["final_error_mm"] for r in members if r["status"] == "done"]
            eps = sorted(r["episodes_to_1mm"] for r in members if r["episodes_to_1mm"] is not None)
            if errs:
                mean = sum(errs) / len(errs)
                std = math.sqrt(sum((e - mean) ** 2 for e in errs) / len(errs))
                err = f"{mean:.3f} +- {std:.3f}"
            else:
                err = ""
            med = _median(eps)
            lines.append(
                "| "
                + " | ".join(
                    [
                        *point,
                        f"{len(errs)}/{len(members)}",
                        err,
                        f"{len(eps)}/{len(errs)}" if errs else "",
                        _fmt(med),
                    ]
                )
                + " |"  # fmt: skip
            )
    if figure:
        lines += ["", f"![final error against each varied key]({figure})"]
    lines.append("")
    return "\n".join(lines)


def _median(v: list):
    if not v:
        return None
    n = len(v)
    return v[n // 2] if n % 2 else (v[n // 2 - 1] + v[n // 2]) / 2
