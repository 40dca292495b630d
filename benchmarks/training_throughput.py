"""Training throughput: episodes per second and peak memory of node perturbation and BPTT.

At the paper's sizes (N = 200, 101 preparation + 270 execution steps, 8 targets, rigid-tendon
plant by default). One episode is one rollout of one target; batched node perturbation counts its
noise-free baseline rollouts. Each learner runs in a process of its own (so that its peak
resident memory is its own), built as ``neuromotor train`` builds it (``training.build``: with
``--compile``, the plant compiled with ``plant.arm.fast_compile_options`` for the learner's batch,
from the cache in ``plant/compile_cache.py``); it takes ``--warmup`` untimed updates (the first
compiles the plant), then ``--updates`` timed ones.

BPTT is timed on its two gradient paths (``bptt``: the fused adjoint of ``neuromotor.adjoint``,
the default; ``bptt-autograd``: eager autograd through every operation) at each ``--bptt-batch``
(8: the targets A-H; more: ``BPTTConfig.random_targets`` on the disk), with the update's
breakdown into forward (preparation, execution, plant, loss), backward and optimizer, the
per-reach cost, and the largest difference between the two paths' gradients at batch 8. Where
``motornet`` is importable (optional; only this script imports it), a BPTT iteration of
MotorNet's ``RigidTendonArm26`` (Thelen muscles, 1 ms) under a 200-unit GRU at the same batch,
270 steps, is timed in the same run, and the ratio printed.

    python benchmarks/training_throughput.py [--updates 5] [--warmup 2] [--draws 64]
        [--learners np seq bptt bptt-autograd] [--bptt-batch 8 64 256] [--threads 1]
        [--compliant] [--compile] [--no-motornet] [--json PATH]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import resource
import subprocess
import sys
import time

import torch

from neuromotor.learning import BPTT, NodePerturbation, NodePerturbationConfig
from neuromotor.training import TrainingConfig, build


def _bptt_config(name: str, batch: int, compliant: bool, compile_plant: bool) -> TrainingConfig:
    cfg = TrainingConfig.make("bptt", compliant_tendon=compliant, compile_plant=compile_plant)
    gradient = "autograd" if name == "bptt-autograd" else "fused"
    extra = max(0, batch - 8)
    learner = dataclasses.replace(cfg.learner, gradient=gradient, random_targets=extra)
    return dataclasses.replace(cfg, learner=learner)


def _learner(name: str, draws: int, compliant: bool, compile_plant: bool, batch: int = 8):
    if name.startswith("bptt"):
        cfg = _bptt_config(name, batch, compliant, compile_plant)
        s = build(cfg)
        return BPTT(cfg.learner, s.net, s.reacher, s.targets)
    learner = (
        NodePerturbationConfig.paper()
        if name == "seq"
        else dataclasses.replace(NodePerturbationConfig.default(), noise_draws=draws)
    )
    cfg = TrainingConfig(learner=learner, compliant_tendon=compliant, compile_plant=compile_plant)
    s = build(cfg)
    return NodePerturbation(learner, s.net, s.reacher, s.targets, torch.Generator().manual_seed(0))


def _bptt_breakdown(learner: BPTT, updates: int) -> dict:
    """Seconds per update of the forward pass, the backward pass and Adam's step, timed apart
    (the learner's own ``step`` does the same work, plus its bookkeeping)."""
    parts = {"forward_s": 0.0, "backward_s": 0.0, "optimizer_s": 0.0}
    for _ in range(updates):
        t0 = time.perf_counter()
        loss = learner.rollout()[1].loss.mean()
        t1 = time.perf_counter()
        learner.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        t2 = time.perf_counter()
        learner.optimizer.step()
        t3 = time.perf_counter()
        parts["forward_s"] += (t1 - t0) / updates
        parts["backward_s"] += (t2 - t1) / updates
        parts["optimizer_s"] += (t3 - t2) / updates
    return parts


def _gradient(learner: BPTT) -> torch.Tensor:
    """The flattened gradient of the mean loss over the training targets at the current weights."""
    loss = learner.rollout(random_targets=False)[1].loss.mean()
    return torch.cat([g.flatten() for g in torch.autograd.grad(loss, learner.params)])


def _child(args) -> dict:
    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    learner = _learner(args.only, args.draws, args.compliant, args.compile, args.batch)
    # at the initial weights: Adam's first steps move each weight by about the step size
    # whatever its gradient, so two runs that differ by rounding part ways within a few updates
    initial_gradient = _gradient(learner) if isinstance(learner, BPTT) and args.batch == 8 else None
    for _ in range(args.warmup):
        learner.step(0.0)
    warmup_s = time.perf_counter() - t0
    episodes, t0, c0 = 0, time.perf_counter(), time.process_time()
    for _ in range(args.updates):
        episodes += learner.step(0.0)["episodes"]
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    out = {
        "episodes_per_update": episodes // args.updates,
        "seconds_per_update": dt / args.updates,
        "cpu_seconds_per_update": cpu / args.updates,
        "episodes_per_s": episodes / dt,
        "warmup_s": warmup_s,
    }
    if isinstance(learner, BPTT):
        out["seconds_per_reach"] = out["seconds_per_update"] / out["episodes_per_update"]
        out.update(_bptt_breakdown(learner, args.updates))
        if initial_gradient is not None:
            out["gradient"] = initial_gradient.tolist()
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return out


def motornet_bptt(batch: int, updates: int, warmup: int, threads: int) -> dict | None:
    """Seconds per BPTT iteration of MotorNet 0.3: ``RigidTendonArm26`` with Thelen muscles at
    1 ms, a GRU of 200 units fed the joint state and the target, 270 steps, the L1 distance of
    the joint state to a target state, backward, one Adam step; or None without MotorNet."""
    try:
        import motornet as mn
    except ImportError:
        return None
    torch.set_num_threads(threads)
    effector = mn.effector.RigidTendonArm26(
        muscle=mn.muscle.RigidTendonHillMuscleThelen(), timestep=1e-3
    )
    gen = torch.Generator().manual_seed(0)
    gru = torch.nn.GRUCell(4 + 4, 200)
    readout = torch.nn.Linear(200, effector.n_muscles)
    opt = torch.optim.Adam([*gru.parameters(), *readout.parameters()], lr=1e-3)
    q0 = torch.tensor([[0.6, 1.2, 0.0, 0.0]]).repeat(batch, 1)
    goal = q0 + 0.2 * torch.rand(batch, 4, generator=gen) * torch.tensor([1.0, 1.0, 0.0, 0.0])

    def iteration() -> None:
        effector.reset(options={"batch_size": batch, "joint_state": q0})
        h = torch.zeros(batch, 200)
        loss = 0.0
        for _ in range(270):
            joint = effector.states["joint"]
            h = gru(torch.cat([joint, goal], -1), h)
            effector.step(torch.sigmoid(readout(h)))
            loss = loss + (effector.states["joint"] - goal).abs().mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    for _ in range(warmup):
        iteration()
    t0 = time.perf_counter()
    for _ in range(updates):
        iteration()
    return {"seconds_per_update": (time.perf_counter() - t0) / updates, "batch": batch}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=5, help="timed updates per learner")
    ap.add_argument("--warmup", type=int, default=2, help="untimed updates first")
    ap.add_argument("--draws", type=int, nargs="+", default=[64], help="noise draws K")
    names = ["np", "seq", "bptt", "bptt-autograd"]
    ap.add_argument("--learners", nargs="+", choices=names, default=names)
    ap.add_argument(
        "--bptt-batch", type=int, nargs="+", default=[8], help="reaches per BPTT update"
    )
    ap.add_argument("--no-motornet", action="store_true", help="skip MotorNet even if present")
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    ap.add_argument("--compliant", action="store_true", help="compliant-tendon plant")
    ap.add_argument("--compile", action="store_true", help="the compiled plant of `train`")
    ap.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    ap.add_argument("--only", help=argparse.SUPPRESS)  # internal: run one learner, print JSON
    ap.add_argument("--batch", type=int, default=8, help=argparse.SUPPRESS)  # internal
    ap.add_argument("--motornet-only", action="store_true", help=argparse.SUPPRESS)  # internal
    args = ap.parse_args(argv)
    if args.motornet_only:
        print(json.dumps(motornet_bptt(args.batch, args.updates, args.warmup, args.threads)))
        return {}
    if args.only:
        args.draws = args.draws[0]
        print(json.dumps(_child(args)))
        return {}
    info = {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
        "torch_threads": args.threads,
        "plant": "compliant tendon" if args.compliant else "rigid tendon",
        "compiled_plant": args.compile,
    }
    print(" ".join(f"{k}={v}" for k, v in info.items()), flush=True)
    jobs = [("np", K, 0) for K in args.draws if "np" in args.learners]
    jobs += [("seq", 0, 0)] if "seq" in args.learners else []
    for name in ("bptt", "bptt-autograd"):
        jobs += [(name, 0, b) for b in args.bptt_batch if name in args.learners]
    results, grads = {}, {}
    env = {**os.environ, "OMP_NUM_THREADS": str(args.threads)}
    common = ["--updates", str(args.updates), "--warmup", str(args.warmup)]
    common += ["--threads", str(args.threads)]
    for name, K, batch in jobs:
        cmd = [sys.executable, __file__, "--only", name, "--draws", str(K), *common]
        cmd += ["--batch", str(batch or 8)]
        cmd += (["--compliant"] if args.compliant else []) + (["--compile"] if args.compile else [])
        out = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        label = {
            "np": f"node-perturbation batched K={K}",
            "seq": "node-perturbation sequential",
            "bptt": f"bptt fused, batch {batch}",
            "bptt-autograd": f"bptt autograd, batch {batch}",
        }[name]
        if "gradient" in r:
            grads[name] = torch.tensor(r.pop("gradient"))
        results[label] = r
        print(
            f"{label:34s} {r['episodes_per_update']:5d} ep/update "
            f"{r['seconds_per_update']:7.3f} s/update {r['episodes_per_s']:8.1f} ep/s "
            f"peak {r['peak_rss_mb']:6.0f} MB (warm-up {r['warmup_s']:.1f} s)",
            flush=True,
        )
        if name.startswith("bptt"):
            print(
                f"{'':34s} forward {1e3 * r['forward_s']:7.1f} ms, backward "
                f"{1e3 * r['backward_s']:7.1f} ms, optimizer {1e3 * r['optimizer_s']:5.2f} ms; "
                f"{1e3 * r['seconds_per_reach']:.3f} ms per reach; CPU "
                f"{1e3 * r['cpu_seconds_per_update']:.1f} ms per update",
                flush=True,
            )
            if not args.no_motornet and not args.compliant:  # right after ours: same load
                cmd = [sys.executable, __file__, "--motornet-only", "--batch", str(batch), *common]
                mn = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True)
                m = json.loads(mn.stdout.strip().splitlines()[-1])
                if m is None:
                    print(f"{'':34s} MotorNet: not installed (pip install motornet); skipped")
                else:
                    ratio = m["seconds_per_update"] / r["seconds_per_update"]
                    r["motornet_seconds_per_update"] = m["seconds_per_update"]
                    print(
                        f"{'':34s} MotorNet 0.3 BPTT iteration, batch {batch}: "
                        f"{m['seconds_per_update']:.3f} s ({ratio:.1f}x ours)",
                        flush=True,
                    )
    if len(grads) == 2:
        a, b = grads["bptt"], grads["bptt-autograd"]
        diff = float((a - b).abs().max() / b.abs().max())
        results["fused_vs_autograd_gradient"] = {"max_abs_diff_over_max": diff}
        print(f"fused against autograd gradient at the initial weights: {diff:.2e} (max/max)")
    out = {"machine": info, "results": results}
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()
