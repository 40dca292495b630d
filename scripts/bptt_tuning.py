"""Short BPTT training runs for tuning ``BPTTConfig`` (the table in docs/learning.md).

    python scripts/bptt_tuning.py OUT_DIR NAME SEEDS EPISODES [KEY=VALUE ...]
    python scripts/bptt_tuning.py table OUT_DIR [OUT_DIR ...]
    python scripts/bptt_tuning.py json OUT.json [--shared] OUT_DIR [OUT_DIR ...]
    python scripts/bptt_tuning.py diagnose RUN_DIR [RUN_DIR ...]
    python scripts/bptt_tuning.py lm-probe RUN_DIR STEPS [TARGET_INDICES]

trains ``TrainingConfig.make("bptt")`` with the ``KEY=VALUE`` overrides (the ``--set`` syntax of
``neuromotor train``) for each seed in SEEDS (comma-separated) into ``OUT_DIR/NAME-seedS``, one
after the other on one torch thread, skipping runs that finished, and prints one line per run:
final and best noise-free mean error, the first update at or below 1 mm, the divergence resets
and the wall time. Tuning uses seeds 0-2 only. ``table`` prints one markdown line per
configuration found in the directories: what differs from the untuned baseline, and per seed the
final error, the best error and the first episode at or below 1 mm. ``json`` writes the same
runs' summaries (one record per run: the configuration's difference from the untuned baseline and
from ``BPTTConfig.default()``, episodes, final and best error, the first episode at or below 1 mm
by the evaluations and by the learner's own rollouts, wall and learner time, the divergence
resets, the torch thread count, and ``shared_machine`` when ``--shared`` says that other work ran
on the machine meanwhile) to OUT.json (docs/data/bptt_tuning.json). ``diagnose`` prints, per
target of a trained run: the final error, the lowest shoulder and highest elbow angle during the
noise-free reach (the joint limits are 0-120 and 0-130 deg) and the largest singular value of the
Jacobian of the final hand position with respect to ``(J_p, B_p, b_p)`` (m per unit weight: how
strongly the weights move that reach's end). ``lm-probe`` takes Levenberg-Marquardt steps from
a run's weights on the residuals of eq. (32) (``sqrt(gamma1) (p - p_d)``, ``sqrt(gamma2) p_dot``)
of all targets or of the comma-separated TARGET_INDICES, the Jacobian by backpropagation through
time (the fused adjoint for the execution network and the arm, ``torch.func`` for the
preparation network), and prints each step's error, damping and length: a probe of the loss
landscape, not a learner (the run directory is not changed).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import torch

from neuromotor.config import override
from neuromotor.training import METRICS, TrainingConfig, train


def summary_line(name: str, m: dict) -> str:
    best = min(e["mean_error_mm"] for e in m["eval_curve"])
    first = m["first_update_below_mm"].get("1")
    first_txt = "-" if first is None else f"{first['episode']} ep / {first['wall_time_s']:.0f} s"
    return (
        f"{name} seed {m['seed']}: final {m['mean_error_mm']:.3f} mm, best {best:.3f} mm, "
        f"1 mm at {first_txt}, resets {len(m['divergence_resets'])}, "
        f"{m['episodes_per_s']:.0f} ep/s, wall {m['wall_time_s']:.0f} s"
    )


def _learner_diff(learner: dict, against: str = "untuned") -> str:
    from neuromotor.config import encode
    from neuromotor.learning.bptt import BPTTConfig

    plain = encode(getattr(BPTTConfig, against)())
    d = [f"{k}={v}" for k, v in learner.items() if k != "type" and plain.get(k, v) != v]
    return ", ".join(d) or against


def _runs(dirs) -> list[dict]:
    runs = []
    for d in dirs:
        for f in sorted(Path(d).glob("*/" + METRICS)):
            m = json.loads(f.read_text())
            if m["method"] == "bptt":
                runs.append({"name": f.parent.name.rsplit("-seed", 1)[0], **m})
    return runs


def write_json(out: str, *args: str) -> None:
    shared = "--shared" in args
    records = []
    for m in _runs([a for a in args if a != "--shared"]):
        first = m["first_update_below_mm"].get("1")
        records.append(
            {
                "name": m["name"],
                "seed": m["seed"],
                "held_out": m["seed"] >= 3,
                "episodes": m["episodes"],
                "vs_untuned": _learner_diff(m["config"]["learner"]),
                "vs_default": _learner_diff(m["config"]["learner"], "default"),
                "learner": m["config"]["learner"],
                "final_error_mm": round(m["mean_error_mm"], 4),
                "final_error_per_target_mm": [round(e, 3) for e in m["final_error_mm"]],
                "best_error_mm": round(min(e["mean_error_mm"] for e in m["eval_curve"]), 4),
                "first_episode_below_1mm": m["first_episode_below_mm"].get("1"),
                "first_update_episode_below_1mm": None if first is None else first["episode"],
                "wall_time_to_1mm_s": None if first is None else round(first["wall_time_s"], 1),
                "wall_time_s": round(m["wall_time_s"], 1),
                "train_time_s": round(m["train_time_s"], 1),
                "episodes_per_s": round(m["episodes_per_s"], 1),
                "resets": len(m["divergence_resets"]),
                "torch_threads": m["machine"]["torch_threads"],
                "cpu_count": m["machine"]["cpu_count"],
                "shared_machine": shared,
                "source": "an earlier run, at an earlier commit"
                if m["name"].startswith("prev-")
                else "this tuning: commit 98ea2aa, plus reset_keeps_scale where set",
            }
        )
    Path(out).write_text(json.dumps(records, indent=1) + "\n")
    print(f"{len(records)} runs -> {out}")


def table(*dirs: str) -> None:
    groups: dict = {}
    for d in dirs:
        for f in sorted(Path(d).glob("*/" + METRICS)):
            m = json.loads(f.read_text())
            if m["method"] != "bptt":
                continue
            key = (_learner_diff(m["config"]["learner"]), m["episodes"])
            groups.setdefault(key, []).append(m)
    print("| configuration | episodes | seed: final / best error, first at or below 1 mm |")
    print("|---|---|---|")
    for (diff, episodes), ms in groups.items():
        cells = []
        for m in sorted(ms, key=lambda m: m["seed"]):
            best = min(e["mean_error_mm"] for e in m["eval_curve"])
            first = m["first_episode_below_mm"].get("1")
            cells.append(
                f"{m['seed']}: {m['mean_error_mm']:.2f} / {best:.2f} mm, "
                + ("-" if first is None else f"{first}")
            )
        print(f"| {diff} | {episodes} | " + "; ".join(cells) + " |")


def diagnose(*dirs: str) -> None:
    import math

    from neuromotor.rollout import simulate
    from neuromotor.training import load_trained

    torch.set_num_threads(1)
    for d in dirs:
        _, s, _ = load_trained(d)
        targets, net = s.targets, s.net
        params = [net.J_p, net.B_p, net.b_p]
        x0 = net.final_state(s.task.input(targets))
        xd = x0.detach().requires_grad_(True)
        with s.arm.eager():
            o = s.reacher.outcome(xd, targets)
            g = [
                torch.autograd.grad(o.hand_pos[:, c].sum(), xd, retain_graph=True)[0]
                for c in (0, 1)
            ]
            with torch.no_grad():
                _, z = s.reacher.exec_net.execute(x0, s.reacher.execution_steps)
                q = simulate(s.arm, z, s.reacher.start_state(len(targets))).q * (180 / math.pi)
        print(f"{d}: mean {float(o.error_mm.detach().mean()):.3f} mm")
        for i, name in enumerate(s.task.target_names):
            rows = []
            for c in (0, 1):
                cot = torch.zeros_like(x0)
                cot[i] = g[c][i]
                gs = torch.autograd.grad(x0, params, cot, retain_graph=True)
                rows.append(torch.cat([t.reshape(-1) for t in gs]))
            sv = float(torch.linalg.svdvals(torch.stack(rows).double())[0])
            print(
                f"  {name}: {float(o.error_mm[i].detach()):7.2f} mm, shoulder min "
                f"{float(q[:, i, 0].min()):6.1f} deg, elbow max {float(q[:, i, 1].max()):6.1f} "
                f"deg, sensitivity {sv:.3g} m"
            )


def lm_probe(run_dir: str, steps: str, indices: str | None = None) -> None:
    import math

    from torch.func import vjp, vmap

    from neuromotor.training import load_trained

    torch.set_num_threads(1)
    _, s, _ = load_trained(run_dir)
    net, task, targets = s.net, s.task, s.targets
    if indices is not None:
        targets = targets[[int(i) for i in indices.split(",")]]
    u = task.input(targets)
    n, N, a = targets.shape[0], net.J_p.shape[0], net.alpha
    w1, w2 = math.sqrt(task.gamma1), math.sqrt(task.gamma2_s2)
    params = [net.J_p, net.B_p, net.b_p]

    def prepare(J, B, b):  # noise-free, as PreparationRNN.final_state
        c = a * (b + u @ B.T)
        x = torch.zeros(n, N, dtype=J.dtype)
        for _ in range(101):
            x = (1 - a) * x + c + a * torch.tanh(x) @ J.T
        return x

    def residuals(x0):  # (batch, 4) and the errors, mm
        k = x0.shape[0] // n
        o = s.reacher.outcome(x0, targets.repeat(k, 1), fused=True)
        return torch.cat(
            [w1 * (o.hand_pos - targets.repeat(k, 1)), w2 * o.hand_vel], -1
        ), o.error_mm

    lam = 1e-3
    for it in range(int(steps)):
        x0, back = vjp(prepare, *[p.detach() for p in params])
        xr = x0.detach().repeat(4, 1).requires_grad_(True)  # one copy per residual component
        r, err = residuals(xr)
        err = err.detach()
        rv = torch.cat([r[:n, c].detach() for c in range(4)]).double()  # row c n + i
        picked = torch.stack([r[c * n : (c + 1) * n, c] for c in range(4)]).sum()
        (G,) = torch.autograd.grad(picked, xr)  # row c n + i: d r_ic / d x0_i
        cot = torch.zeros(4 * n, n, N, dtype=G.dtype)
        rows = torch.arange(4 * n)
        cot[rows, rows % n] = G
        jac = torch.cat([t.reshape(4 * n, -1) for t in vmap(back)(cot)], 1).double()
        loss = float((rv**2).sum() / n)
        K = jac @ jac.T
        while True:
            step = -(jac.T @ torch.linalg.solve(K + lam * torch.eye(4 * n, dtype=K.dtype), rv))
            parts = step.split([p.numel() for p in params])
            with torch.no_grad():
                for p, d in zip(params, parts, strict=True):
                    p.add_(d.view_as(p).to(p))
                r1, e1 = residuals(net.final_state(u))
            if float((r1**2).sum() / n) < loss:
                lam = max(lam / 3, 1e-12)
                break
            with torch.no_grad():  # rejected: back, more damping
                for p, d in zip(params, parts, strict=True):
                    p.sub_(d.view_as(p).to(p))
            lam *= 4
            if lam > 1e6:  # no step found: stay
                e1 = err[:n]
                break
        print(
            f"{it}: {float(err[:n].mean()):.3f} -> {float(e1.mean()):.3f} mm, damping {lam:.2e}, "
            f"step {float(step.norm()):.2e}, per target {[round(v, 2) for v in e1.tolist()]}",
            flush=True,
        )


def main(out: str, name: str, seeds: str, episodes: str, *sets: str) -> None:
    torch.set_num_threads(1)
    for seed in [int(s) for s in seeds.split(",")]:
        d = Path(out) / f"{name}-seed{seed}"
        if not (d / METRICS).exists():
            base = TrainingConfig.make("bptt", seed=seed, episodes=int(episodes))
            config = override(base, ["floor_iterations=0", *sets])
            resume = (d / "checkpoint.pt").exists()
            train(config, d, resume=resume, progress=False, figures=False)
        m = json.loads((d / METRICS).read_text())
        print(summary_line(name, m), flush=True)


if __name__ == "__main__":
    if sys.argv[1] == "table":
        table(*sys.argv[2:])
    elif sys.argv[1] == "json":
        write_json(*sys.argv[2:])
    elif sys.argv[1] == "diagnose":
        diagnose(*sys.argv[2:])
    elif sys.argv[1] == "lm-probe":
        lm_probe(*sys.argv[2:])
    else:
        main(*sys.argv[1:])
