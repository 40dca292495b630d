"""Where gradients stop paying: episodes and time to 1 mm against the number of neurons N.

    python scripts/crossover.py --out runs/crossover [--sizes 50,100,200] [--seed 0] [--docs]

For each N (both networks have N neurons; node perturbation perturbs all N at every preparation
step), node perturbation's default rule is trained until its noise-free mean error first reaches
1 mm (``stop_at_error_mm=1``, evaluations every 2 600 episodes, at most 420 000 episodes) and
the BPTT default for its budget, each in a fresh process on one torch thread, into
``OUT/{np,bptt}-N{N}-seed{s}`` (``--reuse np:200=DIR`` takes an existing run, e.g. the
comparison's). Beside the measurements stands the first-order theory of notebook 02: the
relative squared error of the node-perturbation estimate from K episodes per target is
``eps(K) = c / K`` with ``c = 2 sum_k (D_k + 1) |g_k|^2 / |sum_k g_k|^2`` and ``D_k`` the
effective dimension of target k; ``c`` is computed from the exact sensitivities at the initial
weights and at the weights node perturbation learned. Writes ``OUT/crossover.json`` and
``OUT/crossover.png``; ``--docs`` copies both to docs/data/ and docs/figures/.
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

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from neuromotor.experiments.learner_comparison import first_below  # noqa: E402
from neuromotor.learning import eligibility  # noqa: E402
from neuromotor.networks import PREPARATION_STEPS  # noqa: E402
from neuromotor.training import METRICS, TrainingConfig, build, load_trained  # noqa: E402

NP_SETS = ["stop_at_error_mm=1.0", "eval_every=2600"]


def _train(method: str, n: int, seed: int, out: Path, sets: list[str]) -> None:
    cmd = [sys.executable, "-m", "neuromotor", "train", "--no-progress", "--threads", "1"]
    if (out / "checkpoint.pt").exists():
        cmd += ["--resume", str(out)]
    else:
        cmd += ["--method", method, "--seed", str(seed), "--set", f"n_neurons={n}"]
        cmd += [a for s in sets for a in ("--set", s)] + ["--out", str(out)]
    print(" ".join(cmd), flush=True)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    subprocess.run(cmd, check=True, cwd=ROOT, env=env)


def first_order_constant(setup) -> dict:
    """Notebook 02's ``c = eps(K) K`` and the effective dimensions D_k at ``setup``'s weights."""
    net, reacher, targets = setup.net, setup.reacher, setup.targets
    T, N, n = PREPARATION_STEPS, net.n_neurons, targets.shape[0]
    params = [net.J_p, net.B_p, net.b_p]
    noise0 = torch.zeros(T, n, N, dtype=net.J_p.dtype, requires_grad=True)
    loss, _ = reacher.loss_from_inputs(net, targets, noise0)
    dL_dnoise = torch.autograd.grad(loss.mean(), [noise0, *params])[0]
    G = (dL_dnoise * n).detach()  # (T, n, N): dL_k / dgamma_t
    with torch.no_grad():
        u = reacher.task.input(targets)
        x_p = net(u)
        r_prev = torch.tanh(x_p[:-1])
        frob2 = N * (r_prev**2).sum((0, 2)) + N * T * (u**2).sum(1) + N * T  # ||A_k||_F^2
        G2 = (G**2).sum((0, 2))
        g_k = []
        for k in range(n):
            e = eligibility(G[:, [k]], x_p[:, [k]], u[[k]], torch.ones(1, dtype=G.dtype))
            g_k.append(torch.cat([e.J_p.flatten(), e.B_p.flatten(), e.b_p.flatten()]))
        g_k = torch.stack(g_k).double()
        gk2 = (g_k**2).sum(1)
        D = G2.double() * frob2.double() / gk2
        c = float(2 * ((D + 1) * gk2).sum() / (g_k.sum(0) ** 2).sum())
    return {"c": c, "D_k": D.tolist(), "D_mean": float(D.mean()), "n_weights": g_k.shape[1]}


def _power_fit(x, y) -> tuple[float, float]:
    """``y = a x^b`` by least squares in log-log: (a, b)."""
    b, loga = np.polyfit(np.log(x), np.log(y), 1)
    return float(np.exp(loga)), float(b)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--sizes", default="50,100,200")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--reuse", action="append", default=[], metavar="np|bptt:N=DIR")
    p.add_argument("--docs", action="store_true")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    sizes = [int(v) for v in args.sizes.split(",")]
    reuse = {}
    for r in args.reuse:
        m = re.fullmatch(r"(np|bptt):(\d+)=(.+)", r)
        if not m:
            p.error(f"--reuse wants np:N=DIR or bptt:N=DIR, got {r!r}")
        reuse[(m[1], int(m[2]))] = Path(m[3])
    rows = []
    for n in sizes:
        row = {"n_neurons": n}
        for key, method, sets in (("np", "node-perturbation", NP_SETS), ("bptt", "bptt", [])):
            d = reuse.get((key, n), args.out / f"{key}-N{n}-seed{args.seed}")
            if not (d / METRICS).exists():
                _train(method, n, args.seed, d, sets)
            m = json.loads((d / METRICS).read_text())
            first = {lv: first_below(m, lv) for lv in (10.0, 3.0, 1.0)}
            row[key] = {
                "run": str(d),
                "episodes": m["episodes"],
                "final_error_mm": m["mean_error_mm"],
                "first_episode_mm": {
                    f"{lv:g}": None if f is None else f["episode"] for lv, f in first.items()
                },  # fmt: skip
                "first_wall_time_s_mm": {
                    f"{lv:g}": None if f is None else f["wall_time_s"] for lv, f in first.items()
                },  # fmt: skip
                "ms_per_episode": 1e3 * m["train_time_s"] / m["episodes"],
                "eval_every": m["config"]["eval_every"],
            }
            if key == "np":
                _, trained, _ = load_trained(d)
                row["theory_trained"] = first_order_constant(trained)
        config = TrainingConfig.make(seed=args.seed, n_neurons=n, compile_plant=False)
        row["theory_initial"] = first_order_constant(build(config))
        rows.append(row)
        print(json.dumps(row)[:400], flush=True)
    result = {"seed": args.seed, "sizes": sizes, "rows": rows}
    # the ratios and a power law through the measured points
    for lv in ("10", "3", "1"):
        e_np = [r["np"]["first_episode_mm"][lv] for r in rows]
        e_bp = [r["bptt"]["first_episode_mm"][lv] for r in rows]
        ok = [i for i in range(len(rows)) if e_np[i] and e_bp[i]]
        result[f"episode_ratio_{lv}mm"] = [e_np[i] / e_bp[i] if i in ok else None
                                           for i in range(len(rows))]  # fmt: skip
        if len(ok) >= 2:
            result[f"np_episodes_fit_{lv}mm"] = _power_fit(
                [sizes[i] for i in ok], [e_np[i] for i in ok]
            )
            result[f"bptt_episodes_fit_{lv}mm"] = _power_fit(
                [sizes[i] for i in ok], [e_bp[i] for i in ok]
            )
            t_np = [rows[i]["np"]["first_wall_time_s_mm"][lv] for i in ok]
            t_bp = [rows[i]["bptt"]["first_wall_time_s_mm"][lv] for i in ok]
            a, b = _power_fit([sizes[i] for i in ok], np.array(t_bp) / np.array(t_np))
            result[f"time_ratio_fit_{lv}mm"] = (a, b)
            # N at which BPTT's wall time to the level equals node perturbation's (ratio 1)
            result[f"time_crossover_N_{lv}mm"] = float(np.exp(-np.log(a) / b)) if b else None
    result["theory_c_fit_initial"] = _power_fit(sizes, [r["theory_initial"]["c"] for r in rows])
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "crossover.json").write_text(json.dumps(result, indent=1))
    _figure(result, args.out / "crossover.png")
    print(json.dumps({k: v for k, v in result.items() if k != "rows"}, indent=1))
    if args.docs:
        (ROOT / "docs" / "data").mkdir(exist_ok=True)
        shutil.copyfile(args.out / "crossover.json", ROOT / "docs" / "data" / "crossover.json")
        shutil.copyfile(args.out / "crossover.png", ROOT / "docs" / "figures" / "crossover.png")


def _figure(result: dict, path: Path) -> None:
    from neuromotor.plotting import plt, save

    rows, sizes = result["rows"], np.array(result["sizes"], dtype=float)
    fig, axes = plt.subplots(1, 2, figsize=(11.5, 4.3))
    for lv, marker in (("10", "s"), ("3", "^"), ("1", "o")):
        for c, (key, label) in enumerate((("np", "node perturbation"), ("bptt", "BPTT"))):
            e = [r[key]["first_episode_mm"][lv] for r in rows]
            t = [r[key]["first_wall_time_s_mm"][lv] for r in rows]
            kw = dict(color=f"C{c}", marker=marker, label=f"{label}, {lv} mm")
            axes[0].plot(sizes, [np.nan if v is None else v for v in e], **kw)
            axes[1].plot(sizes, [np.nan if v is None else v for v in t], **kw)
    # theory: c(N) at the initial weights, scaled through node perturbation's largest-N point
    c0 = np.array([r["theory_initial"]["c"] for r in rows])
    e1 = rows[-1]["np"]["first_episode_mm"]["1"]
    if e1:
        axes[0].plot(sizes, e1 * c0 / c0[-1], "k--", lw=1, label="first order: c(N), scaled")
    for ax, ylabel in zip(
        axes, ("episodes to the level", "wall time to the level (s)"), strict=True
    ):
        ax.set(xscale="log", yscale="log", xlabel="N (neurons of each network)", ylabel=ylabel)
        ax.set_xticks(sizes, [str(int(v)) for v in sizes])
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    save(fig, str(path))


if __name__ == "__main__":
    main()
