"""The gradient-free learners beside node perturbation: the k sweep, the estimators, five seeds.

    python scripts/subspace_learners.py --out runs/subspace            # train + report
    python scripts/subspace_learners.py --out runs/subspace --docs     # also the docs

Trains every run of ``RUNS`` (``neuromotor train`` in a fresh process, one torch thread, runs
that finished kept, interrupted ones resumed) into ``OUT/NAME-seedS``, then writes
``OUT/subspace_learners.json`` (the measures of
``neuromotor.experiments.learner_comparison.run_measures`` per run, with the settings that
differ from the method's default), ``OUT/subspace_learners.md`` (the table) and
``OUT/subspace_learners.png`` (error against episodes: the k sweep, and the learners on five
seeds). ``--docs`` copies the table into docs/learning.md (between its ``subspace-learners``
markers), the figure to docs/figures/ and the JSON to docs/data/ (notebook 02 reads it).
``--only GROUP`` trains one group of runs (``k``, ``estimators``, ``seeds``).

    python scripts/subspace_learners.py --cosines docs/data/subspace_cosine.json

measures instead how much of the exact gradient each estimator sees (no training): at the
initial weights of seed 0 and at the shipped node-perturbation run, the cosine between the exact
``dL/dW`` (autograd through the plant) and (a) its part through the projection of
``dL/dx_e(0)`` on the top-k Gramian directions, k = 2 ... 200, (b) the estimators' estimates at
several probe sizes h (k = 16; the reward estimator with 4 pairs, 3 draws).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from neuromotor.experiments.learner_comparison import (  # noqa: E402
    _median,
    error_curves,
    run_measures,
)
from neuromotor.training import METRICS  # noqa: E402

DOC = ROOT / "docs" / "learning.md"
EAGER = ("compile_plant=false",)  # the sweep's many batch sizes: no compilation per size
SWEEP_EPISODES = 30_000
SEED_EPISODES = 60_000

RUNS = [  # (group, label, method, seeds, episodes, overrides)
    *[
        ("k", f"k = {k}", "subspace", (0,), SWEEP_EPISODES, (f"learner.k={k}", *EAGER))
        for k in (2, 4, 8, 16, 32)
    ],
    (
        "k",
        "k = 200, identity basis (full rank)",
        "subspace",
        (0,),
        SWEEP_EPISODES,
        ("learner.basis=identity", "learner.k=200", *EAGER),
    ),  # fmt: skip
    (
        "estimators",
        "k = 16, random basis",
        "subspace",
        (0,),
        SWEEP_EPISODES,
        ("learner.basis=random", *EAGER),
    ),  # fmt: skip
    (
        "estimators",
        "k = 16, coordinate",
        "subspace",
        (0,),
        SWEEP_EPISODES,
        ("learner.estimator=coordinate", *EAGER),
    ),  # fmt: skip
    (
        "estimators",
        "k = 8, forward",
        "subspace",
        (0,),
        SWEEP_EPISODES,
        ("learner.estimator=forward", "learner.k=8", *EAGER),
    ),  # fmt: skip
    ("seeds", "subspace perturbation (default)", "subspace", (0, 1, 2, 3, 4), SEED_EPISODES, ()),
    (
        "seeds",
        "node perturbation, noise at the last step only",
        "node-perturbation",
        (0, 1, 2, 3, 4),
        SEED_EPISODES,
        (),
    ),  # fmt: skip
]


def _slug(label: str) -> str:
    keep = "".join(ch if ch.isalnum() else "-" for ch in label.lower())
    return "-".join(filter(None, keep.split("-")))[:48]


def _train(method: str, seed: int, episodes: int, sets, out: Path) -> None:
    cmd = [sys.executable, "-m", "neuromotor", "train", "--method", method, "--seed", str(seed)]
    cmd += ["--episodes", str(episodes), "--no-progress", "--threads", "1"]
    for kv in sets:
        cmd += ["--set", kv]
    cmd += ["--resume", str(out)] if (out / "checkpoint.pt").exists() else ["--out", str(out)]
    print(" ".join(cmd), flush=True)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    subprocess.run(cmd, check=True, cwd=ROOT, env=env)


def _sets(method: str, overrides) -> list[str]:
    if method == "node-perturbation" and not any(o.startswith("learner=") for o in overrides):
        return [*overrides, "learner.sigma=0.3", "learner.noise_steps=1"]
    return list(overrides)


def table_markdown(summary: dict) -> str:
    lines = [
        "| group | learner | seed | episodes per update | final error | first at or below 1 mm "
        "| wall time to 1 mm | time per episode | peak memory |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in summary["runs"]:
        m = r["measures"]
        first = m["first_1mm_episode"]
        wall = m["first_1mm_wall_time_s"]
        mem = "-" if m["peak_rss_mib"] is None else f"{m['peak_rss_mib']:.0f} MiB"
        lines.append(
            f"| {r['group']} | {r['label']} | {m['seed']} | {r['episodes_per_update']} | "
            f"{m['final_error_mm']:.2f} mm | {'not reached' if first is None else _n(first)} "
            f"| {'-' if wall is None else f'{wall:.0f} s'} | {m['ms_per_episode']:.2f} ms | "
            f"{mem} |"
        )
    for label, med in summary["median"].items():
        f = med["first_1mm_episode"]
        lines.append(
            f"| seeds | {label} | median | | {med['final_error_mm']:.2f} mm | "
            f"{'not reached' if f is None else _n(f)} | | | |"
        )
    return "\n".join(lines)


def _n(v) -> str:
    """An episode count with thin spaces between the thousands."""
    return f"{v:,.0f}".replace(",", "\u2009")


def cosines(path: Path) -> dict:
    """The cosines of the module docstring, written to ``path`` (JSON) and returned."""
    import torch

    from neuromotor.learning.subspace import SubspaceConfig, SubspacePerturbation, gramian_basis
    from neuromotor.training import TrainingConfig, build, load_trained

    torch.set_num_threads(1)

    def flat(ts):
        return torch.cat([t.reshape(-1) for t in ts])

    def cos(a, b) -> float:
        return float(a @ b / (a.norm() * b.norm()))

    out = {"threads": 1, "states": {}}
    states = {
        "initial weights, seed 0": build(TrainingConfig.make(seed=0, compile_plant=False)),
        "trained (shipped node-perturbation run, seed 0)": load_trained(
            ROOT / "neuromotor" / "pretrained" / "np-two-rnn-seed0"
        )[1],
    }
    for name, s in states.items():
        net, reacher, targets = s.net, s.reacher, s.targets
        params = [net.J_p, net.B_p, net.b_p]
        x = net.final_state(s.task.input(targets))
        xl = x.detach().requires_grad_(True)
        o = reacher.outcome(xl, targets)
        (g_x,) = torch.autograd.grad(o.loss.mean(), xl)
        g = flat(torch.autograd.grad(x, params, g_x, retain_graph=True))
        entry = {"mean_error_mm": float(o.error_mm.mean()), "projection": {}, "estimators": {}}
        for k in (2, 4, 8, 16, 32, 64, 128, 200):
            U = gramian_basis(s.exec_net, k)
            p_x = g_x @ U @ U.T
            share = float((p_x.norm(dim=1) / g_x.norm(dim=1)).mean())
            g_k = flat(torch.autograd.grad(x, params, p_x, retain_graph=True))
            entry["projection"][str(k)] = {"x_share": share, "weights_cosine": cos(g_k, g)}
        for est, extra in (("coordinate", {}), ("forward", {}), ("reward", {"pairs": 4})):
            for h in (1e-3, 1e-2, 5e-2):
                cfg = SubspaceConfig(k=16, estimator=est, h=h, h_reference_mm=None, **extra)
                vals = []
                for draw in range(3 if est == "reward" else 1):
                    gen = torch.Generator().manual_seed(draw)
                    learner = SubspacePerturbation(cfg, net, reacher, targets, gen)
                    vals.append(cos(flat(learner.gradient_estimate(learner.probe())), g))
                entry["estimators"][f"{est}, h = {h:g}"] = vals
        out["states"][name] = entry
        print(name, json.dumps(entry, indent=1), flush=True)
    path.write_text(json.dumps(out, indent=1))
    return out


def cosine_markdown(data: dict) -> str:
    """The cosine table of the docs from ``cosines``' JSON."""
    states = list(data["states"].items())
    head = " | ".join(f"{name} ({e['mean_error_mm']:.1f} mm)" for name, e in states)
    lines = [f"| what | {head} |", "|---|" + "---|" * len(states)]
    for k in states[0][1]["projection"]:
        cells = [
            f"{e['projection'][k]['weights_cosine']:.2f} "
            f"({100 * e['projection'][k]['x_share']:.0f}% of dL/dx_e(0))"
            for _, e in states
        ]
        lines.append(f"| projection on the top {k} | " + " | ".join(cells) + " |")
    for est in states[0][1]["estimators"]:
        cells = []
        for _, e in states:
            v = e["estimators"][est]
            cells.append(f"{v[0]:.2f}" if len(v) == 1 else f"{min(v):.2f} to {max(v):.2f}")
        lines.append(f"| k = 16, {est} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _into(doc: Path, name: str, block: str) -> None:
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    text = doc.read_text()
    if begin not in text or end not in text:
        sys.exit(f"{doc} lacks the {begin} / {end} markers")
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    doc.write_text(head + begin + "\n" + block + "\n" + end + tail)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cosines", type=Path, default=None, metavar="JSON")
    p.add_argument("--out", type=Path)
    p.add_argument("--only", choices=sorted({r[0] for r in RUNS}), default=None)
    p.add_argument(
        "--no-train", action="store_true", help="report the finished runs (or cosines) only"
    )
    p.add_argument("--docs", action="store_true", help="write the docs table, figure and data")
    args = p.parse_args(argv)
    if args.cosines is not None:
        data = json.loads(args.cosines.read_text()) if args.no_train else cosines(args.cosines)
        print(cosine_markdown(data))
        if args.docs:
            _into(DOC, "subspace-cosines", cosine_markdown(data))
        return
    if args.out is None:
        p.error("--out is required (or --cosines)")
    runs = []
    for group, label, method, seeds, episodes, overrides in RUNS:
        for seed in seeds:
            d = args.out / f"{_slug(label)}-seed{seed}"
            if not (d / METRICS).exists():
                if args.no_train or (args.only and args.only != group):
                    continue
                _train(method, seed, episodes, _sets(method, overrides), d)
            metrics = json.loads((d / METRICS).read_text())
            runs.append((group, label, d, metrics))
    if not runs:
        sys.exit("no finished runs")
    out = {"runs": [], "median": {}}
    for group, label, d, m in runs:
        per = m["episodes"] / max(m["updates"], 1)
        out["runs"].append({
            "group": group, "label": label, "dir": "/".join(d.parts[-2:]),
            "episodes_per_update": round(per), "measures": run_measures(m),
            "learner": m["config"]["learner"],
        })  # fmt: skip
    for label in {r["label"] for r in out["runs"] if r["group"] == "seeds"}:
        ms = [r["measures"] for r in out["runs"] if r["label"] == label]
        if len(ms) == 5:
            out["median"][label] = {
                k: _median([x[k] for x in ms])
                for k in ("final_error_mm", "first_1mm_episode", "first_1mm_wall_time_s")
            }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "subspace_learners.json").write_text(json.dumps(out, indent=1))
    table = table_markdown(out)
    (args.out / "subspace_learners.md").write_text(table + "\n")
    fig = args.out / "subspace_learners.png"
    _figure(runs, fig)
    print(table)
    if args.docs:
        _into(DOC, "subspace-learners", table)
        shutil.copyfile(fig, ROOT / "docs" / "figures" / "subspace_learners.png")
        shutil.copyfile(
            args.out / "subspace_learners.json", ROOT / "docs" / "data" / "subspace_learners.json"
        )
        print(f"wrote the table into {DOC}, the figure and docs/data/subspace_learners.json")


def _figure(runs, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(13, 4.5), sharey=True)
    groups = {"k": axes[0], "estimators": axes[0], "seeds": axes[1]}
    colors: dict = {}
    for group, label, _, m in runs:
        ax = groups[group]
        c = colors.setdefault(label, f"C{len(colors) % 10}")
        e = error_curves(m, "episode")
        seen = label in {h.get_label() for h in ax.get_lines()}
        ax.plot(e[:, 0], e[:, 1], color=c, lw=1.2, label=None if seen else label)
    shipped = ROOT / "neuromotor" / "pretrained" / "np-two-rnn-seed0" / METRICS
    if shipped.exists():  # node perturbation's default, for reference, over the same episodes
        e = error_curves(json.loads(shipped.read_text()), "episode")
        for ax, stop in zip(axes, (SWEEP_EPISODES, SEED_EPISODES), strict=True):
            keep = e[:, 0] <= stop + 5_200
            ax.plot(e[keep, 0], e[keep, 1], "k--", lw=1.2,
                    label="node perturbation (default), seed 0, shipped run")  # fmt: skip
    titles = ("seed 0: the dimension k of the subspace", "five seeds")
    for ax, title in zip(axes, titles, strict=True):
        ax.axhline(1.0, color="k", lw=0.6, ls="--")
        ax.set(xlabel="episodes", yscale="log", title=title)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("noise-free mean error over A-H, mm")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
