"""Device check: plant and training throughput, a device-vs-CPU training run, the 40-target search.

Run by ``benchmarks/device_check.sh`` (same options; exit status 1 when a part failed). Four
parts, each written to the JSON file as soon as it is measured (a part that fails records its
error and the others go on):

1. ``plant``: steps/s of a record-free, gradient-free rollout of the rigid-tendon ``Arm``
   (float32) from postures in the joint range under random excitations, at batch 1 to 65 536,
   eager, and compiled (``Arm.compile()``) at ``--compile-batches`` (compile time reported).
2. ``training``: episodes/s of node perturbation (the default batched rule: 8 x 64 noisy + 8
   noise-free rollouts per update) and of BPTT (8 targets per update), on the device and on the
   CPU in the same run; one warm-up update, then ``--updates`` timed ones.
3. ``device_vs_cpu``: one short training run (``train``, same config and seed, eager plant) on
   the device and on the CPU: both final mean errors and their difference. On a GPU they differ
   by rounding (other kernels, other summation orders), which training, a chaotic process,
   amplifies over the updates.
4. ``search``: generalization to 40 new targets (CMA-ES in the 2-d latent space, 10 iterations of
   10 candidates per target, from the shipped trained run): wall time and mean error, device and
   CPU.

``--tiny`` shrinks every size so that the whole check runs on a CPU in well under a minute (the
test suite runs it that way); its numbers are not measurements.

    python benchmarks/device_check.py --device cuda --out device_check.json
    python benchmarks/device_check.py --device cpu --tiny --out /tmp/check.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import tempfile
import time
from pathlib import Path

import torch

from neuromotor.devices import resolve_device

BATCHES = (1, 4, 16, 64, 256, 1024, 4096, 16384, 65536)


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _machine(device: torch.device) -> dict:
    info = {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "device": str(device),
    }
    if device.type == "cuda":
        p = torch.cuda.get_device_properties(device)
        info.update(
            gpu=p.name,
            gpu_memory_gib=round(p.total_memory / 2**30, 1),
            cuda=torch.version.cuda,
            cudnn=torch.backends.cudnn.version(),
        )
    return info


def _peak_memory_mib(device: torch.device) -> float | None:
    if device.type != "cuda":
        return None
    return round(torch.cuda.max_memory_allocated(device) / 2**20, 1)


# ---------------------------------------------------------------------------- 1. plant
def _plant_inputs(batch: int, steps: int, device: torch.device):
    g = torch.Generator().manual_seed(0)
    lo = torch.tensor([0.3, 0.3], dtype=torch.float64)
    hi = torch.tensor([1.5, 1.8], dtype=torch.float64)
    q0 = lo + (hi - lo) * torch.rand(batch, 2, generator=g, dtype=torch.float64)
    u = 0.5 * torch.rand(steps, batch, 9, generator=g, dtype=torch.float64)
    return q0.float().to(device), u.float().to(device)


def _time_rollout(arm, batch: int, steps: int, device, repeats: int, budget_s: float) -> dict:
    q0, u = _plant_inputs(batch, steps, device)
    with torch.no_grad():
        state0 = arm.rest_state(q0, 0.05)
        if device.type == "cuda":
            torch.cuda.reset_peak_memory_stats(device)
        t0 = time.perf_counter()
        arm.rollout(state0, u[: min(steps, 20)], record=False)  # warm-up (compiles if compiled)
        _sync(device)
        warmup = time.perf_counter() - t0
        best, spent = math.inf, 0.0
        for _ in range(repeats):
            t0 = time.perf_counter()
            arm.rollout(state0, u, record=False)
            _sync(device)
            dt = time.perf_counter() - t0
            best, spent = min(best, dt), spent + dt
            if spent >= budget_s:
                break
    return {
        "batch": batch,
        "steps_per_s": steps / best,
        "sample_steps_per_s": batch * steps / best,
        "warmup_s": warmup,
        "peak_memory_mib": _peak_memory_mib(device),
    }


def plant(device, batches, compile_batches, steps, repeats, budget_s, log) -> dict:
    from neuromotor.plant.arm import Arm

    out = {"steps": steps, "dtype": "float32", "tendon": "rigid", "eager": [], "compiled": []}
    arm = Arm().to(device)
    for b in batches:
        r = _time_rollout(arm, b, steps, device, repeats, budget_s)
        out["eager"].append(r)
        log(f"plant eager    batch {b:6d}: {r['steps_per_s']:10.1f} steps/s")
    for b in compile_batches:
        carm = Arm().to(device)
        try:
            carm.compile()
            r = _time_rollout(carm, b, steps, device, repeats, budget_s)
        except Exception as exc:  # noqa: BLE001 - recorded, the check goes on
            r = {"batch": b, "error": f"{type(exc).__name__}: {exc}"[:400]}
        out["compiled"].append(r)
        log(f"plant compiled batch {b:6d}: {r.get('steps_per_s', float('nan')):10.1f} steps/s")
    return out


# ---------------------------------------------------------------------------- 2. training
def _learner_throughput(device, method: str, tiny: bool, updates: int) -> dict:
    from neuromotor.learning import BPTT, BPTTConfig, NodePerturbation, NodePerturbationConfig
    from neuromotor.training import TrainingConfig, build

    s = build(TrainingConfig(compile_plant=False), device)
    if method == "bptt":
        learner = BPTT(BPTTConfig(), s.net, s.reacher, s.targets)
    else:
        cfg = NodePerturbationConfig.default()
        if tiny:
            cfg = dataclasses.replace(cfg, noise_draws=2)
        learner = NodePerturbation(
            cfg, s.net, s.reacher, s.targets, torch.Generator().manual_seed(0)
        )
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    learner.step(0.0)  # warm-up
    _sync(device)
    episodes, t0 = 0, time.perf_counter()
    for _ in range(updates):
        episodes += learner.step(0.0)["episodes"]
    _sync(device)
    dt = time.perf_counter() - t0
    return {
        "episodes_per_update": episodes // updates,
        "seconds_per_update": dt / updates,
        "episodes_per_s": episodes / dt,
        "peak_memory_mib": _peak_memory_mib(device),
    }


def training(device, tiny: bool, updates: int, log) -> dict:
    out = {}
    devices = [device] + ([torch.device("cpu")] if device.type != "cpu" else [])
    for method in ("node-perturbation", "bptt"):
        for d in devices:
            r = _learner_throughput(d, method, tiny, updates)
            out[f"{method} {d}"] = r
            log(f"training {method:17s} {str(d):6s}: {r['episodes_per_s']:8.1f} episodes/s")
    return out


# ---------------------------------------------------------------------------- 3. device vs CPU
def device_vs_cpu(device, tiny: bool, updates: int, log) -> dict:
    from neuromotor.config import override
    from neuromotor.training import TrainingConfig, train

    per_update = 24 if tiny else 520
    changes = [
        f"episodes={updates * per_update}",
        f"eval_every={per_update}",
        "compile_plant=false",
        "floor_iterations=0",
        "seed=0",
    ] + (["learner.noise_draws=2"] if tiny else [])
    config = override(TrainingConfig.make(), changes)
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, d in (("device", device), ("cpu", torch.device("cpu"))):
            t0 = time.perf_counter()
            m = train(config, Path(tmp) / name, progress=False, figures=False, device=d)
            runs[name] = {
                "device": str(d),
                "mean_error_mm": m["mean_error_mm"],
                "final_error_mm": m["final_error_mm"],
                "error_curve_mm": m["error_curve_mm"],
                "wall_time_s": time.perf_counter() - t0,
            }
    a, b = runs["device"], runs["cpu"]
    out = {
        "episodes": config.episodes,
        "seed": config.seed,
        "runs": runs,
        "mean_error_difference_mm": a["mean_error_mm"] - b["mean_error_mm"],
        "max_target_difference_mm": max(
            abs(x - y) for x, y in zip(a["final_error_mm"], b["final_error_mm"], strict=True)
        ),
    }
    log(
        f"device vs cpu after {config.episodes} episodes: {a['mean_error_mm']:.4f} vs "
        f"{b['mean_error_mm']:.4f} mm (difference {out['mean_error_difference_mm']:+.2e} mm)"
    )
    return out


# ---------------------------------------------------------------------------- 4. search
def search(device, tiny: bool, log) -> dict:
    from neuromotor import pretrained
    from neuromotor.experiments._context import TARGET_SAMPLE_SEED, uniform_in_circle, write_targets
    from neuromotor.generalization.experiment import generalize

    n, iterations, popsize = (3, 2, 4) if tiny else (40, 10, 10)
    out = {"targets": n, "iterations": iterations, "popsize": popsize}
    with tempfile.TemporaryDirectory() as tmp:
        csv = write_targets(
            Path(tmp) / "targets.csv",
            uniform_in_circle(n, 0.14, TARGET_SAMPLE_SEED),
            header=("angle_deg", "radius_m"),
        )
        for d in dict.fromkeys([device, torch.device("cpu")]):
            t0 = time.perf_counter()
            r = generalize(pretrained.run_dir(), csv, Path(tmp) / str(d).replace(":", "_"),
                           iterations=iterations, popsize=popsize, figures=False,
                           device=d)  # fmt: skip
            out[str(d)] = {"wall_time_s": time.perf_counter() - t0,
                           "mean_error_mm": r["mean_error_mm"]}  # fmt: skip
            log(f"search {n} targets on {d}: {out[str(d)]['wall_time_s']:.1f} s, "
                f"{r['mean_error_mm']:.3f} mm")  # fmt: skip
    return out


# ---------------------------------------------------------------------------- main
def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cuda", help="device to check (default cuda)")
    ap.add_argument("--out", default="device_check.json", metavar="JSON")
    ap.add_argument("--tiny", action="store_true", help="tiny sizes (a test of the script)")
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    ap.add_argument("--batches", type=int, nargs="+", default=None, help="plant batch sizes")
    ap.add_argument(
        "--compile-batches", type=int, nargs="*", default=None,
        help="batches timed with the compiled plant too (default 1 1024 65536; none with --tiny)",
    )  # fmt: skip
    ap.add_argument("--updates", type=int, default=3, help="timed training updates")
    ap.add_argument("--train-updates", type=int, default=5, help="updates of the device-vs-CPU run")
    ap.add_argument("--budget", type=float, default=3.0, help="seconds per plant measurement")
    ap.add_argument(
        "--parts", nargs="+", default=["plant", "training", "device_vs_cpu", "search"],
        choices=["plant", "training", "device_vs_cpu", "search"],
    )  # fmt: skip
    args = ap.parse_args(argv)
    try:
        device = resolve_device(args.device, name="--device")
    except ValueError as exc:
        ap.error(str(exc))
    torch.set_num_threads(args.threads)
    batches = args.batches or ((1, 4) if args.tiny else BATCHES)
    compile_batches = args.compile_batches
    if compile_batches is None:
        compile_batches = () if args.tiny else (1, 1024, 65536)
    steps = 10 if args.tiny else 270
    result = {"machine": _machine(device), "tiny": args.tiny, "parts": {}}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)

    def log(line: str) -> None:
        print(line, flush=True)

    t_all = time.perf_counter()
    for part in args.parts:
        t0 = time.perf_counter()
        try:
            if part == "plant":
                r = plant(device, batches, compile_batches, steps, 3, args.budget, log)
            elif part == "training":
                r = training(device, args.tiny, 1 if args.tiny else args.updates, log)
            elif part == "device_vs_cpu":
                r = device_vs_cpu(device, args.tiny, 2 if args.tiny else args.train_updates, log)
            else:
                r = search(device, args.tiny, log)
        except Exception as exc:  # noqa: BLE001 - recorded, the next part goes on
            r = {"error": f"{type(exc).__name__}: {exc}"[:600]}
            log(f"{part}: FAILED, {r['error']}")
        r["wall_time_s"] = time.perf_counter() - t0
        result["parts"][part] = r
        result["wall_time_s"] = time.perf_counter() - t_all
        out.write_text(json.dumps(result, indent=1))  # after every part: a cut run keeps them
    log(f"wrote {out} ({result['wall_time_s']:.0f} s)")
    return result


if __name__ == "__main__":
    parts = main()["parts"].values()
    raise SystemExit(1 if any("error" in p for p in parts) else 0)
