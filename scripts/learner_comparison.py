"""BPTT against node perturbation on five seeds: the runs, the table and the figure of the docs.

    python scripts/learner_comparison.py --out runs/learner-comparison          # train + report
    python scripts/learner_comparison.py --out runs/learner-comparison --docs   # also the docs

Each method's default configuration (``neuromotor train --method node-perturbation|bptt``, one
torch thread, nothing else changed) is trained for every seed into ``OUT/{np,bptt}-seed{s}``,
one run at a time, each in a fresh process (so that its peak memory is its own); runs that
finished are kept, interrupted ones resumed. ``--reuse np:0=DIR`` takes an existing run
instead (its configuration must be the default's). Then ``OUT/comparison.json`` (every measure
of ``neuromotor.experiments.learner_comparison.summarize``), ``OUT/comparison.md`` (the table)
and ``OUT/learner_comparison.png`` (the figure) are written; ``--docs`` also copies the table
into docs/experiments/motion_learning.md (between its ``learner-comparison`` markers), the
figure to docs/figures/learner_comparison.png and the summary to
docs/data/learner_comparison.json (notebook 02 reads it).

Cost on one thread of a 2-core x86_64 VM (measured with the CPU shared): a node-perturbation run
about 10 minutes alone, a BPTT run about 5; the whole comparison, ten runs, about 75 minutes
alone. Wall times depend on the machine and on what else runs; episodes do not.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from neuromotor.experiments.learner_comparison import (  # noqa: E402
    error_curves,
    summarize,
    table_markdown,
)
from neuromotor.training import METRICS, TrainingConfig, _config_diff  # noqa: E402

METHODS = {"np": ("node-perturbation", "node perturbation"), "bptt": ("bptt", "BPTT")}
DOC = ROOT / "docs" / "experiments" / "motion_learning.md"
BEGIN, END = "<!-- learner-comparison:begin -->", "<!-- learner-comparison:end -->"


def _train(method: str, seed: int, out: Path) -> None:
    cmd = [sys.executable, "-m", "neuromotor", "train", "--method", method, "--seed", str(seed)]
    cmd += ["--no-progress", "--threads", "1"]
    cmd += ["--resume", str(out)] if (out / "checkpoint.pt").exists() else ["--out", str(out)]
    print(" ".join(cmd), flush=True)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    subprocess.run(cmd, check=True, cwd=ROOT, env=env)


def _short(path: Path) -> str:
    return "/".join(Path(path).parts[-2:])


def _check_default(metrics: dict, method: str, where: Path) -> None:
    want = TrainingConfig.make(method, seed=metrics["seed"]).to_dict()
    diff = _config_diff(metrics["config"], want)
    if diff:
        print(f"note: {where} differs from the default: " + "; ".join(diff), file=sys.stderr)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--seeds", default="0,1,2,3,4")
    p.add_argument("--reuse", action="append", default=[], metavar="np|bptt:SEED=DIR")
    p.add_argument("--no-train", action="store_true", help="report the finished runs only")
    p.add_argument("--docs", action="store_true", help="write the docs table and figure")
    args = p.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    reuse = {}
    for r in args.reuse:
        m = re.fullmatch(r"(np|bptt):(\d+)=(.+)", r)
        if not m:
            p.error(f"--reuse wants np:SEED=DIR or bptt:SEED=DIR, got {r!r}")
        reuse[(m[1], int(m[2]))] = Path(m[3])
    runs = {}
    for key, (method, label) in METHODS.items():
        runs[label] = []
        for seed in seeds:
            d = reuse.get((key, seed), args.out / f"{key}-seed{seed}")
            if not (d / METRICS).exists():
                if args.no_train or (key, seed) in reuse:
                    sys.exit(f"{d / METRICS} is missing")
                _train(method, seed, d)
            metrics = json.loads((d / METRICS).read_text())
            _check_default(metrics, method, d)
            runs[label].append(metrics)
    summary = summarize(runs)
    summary["seeds"] = seeds
    summary["run_dirs"] = {  # the runs' last two folders: no paths of this machine in the docs
        label: [_short(reuse.get((k, s), args.out / f"{k}-seed{s}")) for s in seeds]
        for k, (_, label) in METHODS.items()
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "comparison.json").write_text(json.dumps(summary, indent=1))
    table = table_markdown(summary)
    (args.out / "comparison.md").write_text(table + "\n")
    from neuromotor.plotting.learning import plot_learner_bands

    fig = args.out / "learner_comparison.png"
    plot_learner_bands(
        {k: [error_curves(m, "episode") for m in v] for k, v in runs.items()},
        {k: [error_curves(m, "wall_time_s") for m in v] for k, v in runs.items()},
        fig,
        title=f"default configurations, seeds {', '.join(map(str, seeds))}, one thread",
    )
    print(table)
    print(json.dumps({"median": summary["median"], "ratio": summary["ratio"]}, indent=1))
    if args.docs:
        text = DOC.read_text()
        if BEGIN not in text or END not in text:
            sys.exit(f"{DOC} lacks the {BEGIN} / {END} markers")
        head, rest = text.split(BEGIN, 1)
        _, tail = rest.split(END, 1)
        DOC.write_text(head + BEGIN + "\n" + table + "\n" + END + tail)
        shutil.copyfile(fig, ROOT / "docs" / "figures" / "learner_comparison.png")
        (ROOT / "docs" / "data").mkdir(exist_ok=True)
        shutil.copyfile(
            args.out / "comparison.json", ROOT / "docs" / "data" / "learner_comparison.json"
        )
        print(
            f"wrote the table into {DOC}, docs/figures/learner_comparison.png and "
            "docs/data/learner_comparison.json"
        )


if __name__ == "__main__":
    main()
