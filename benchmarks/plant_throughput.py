"""Plant throughput: rollout steps per second of ``neuromotor.plant.Arm``.

For each tendon model (rigid, compliant), mode ("sim": a rollout without gradients; "bptt": the
same rollout with the graph kept and a backward pass through it) and batch size, times a
``--steps``-step rollout (270, the execution period, by default) and reports rollout steps per
second (one step advances the whole batch) and sample-steps per second (batch x steps/s).

Where ``motornet`` is importable (optional, GPLv3; only this script imports it) its
``RigidTendonArm26`` with ``RigidTendonHillMuscleThelen`` is timed on the same batches and the
ratio printed; where ``opensim`` is importable, one 0.27 s episode of the reduced OpenSim model
is timed and compared with a batch-1 episode of the arm.

Usage::

    python benchmarks/plant_throughput.py [--batches 1 64 1024] [--tendons rigid compliant]
        [--modes sim bptt] [--steps 270] [--dtype float32|float64]
        [--compile [--chunk-steps K] [--cpp-wrapper] [--layout batch-first|batch-last]]
        [--repeats 3] [--budget 3] [--threads N] [--no-motornet] [--no-opensim]
        [--opensim-accuracy 1e-5] [--opensim-repeats 1] [--json PATH]

The JSON written by ``--json`` is ``{"torch": str, "threads": int, "results": [{"tendon":
"rigid"|"compliant", "mode": "sim"|"bptt", "batch": int, "steps_per_s": float}, ...]}``.
Timings are wall-clock: after a 20-step warm-up rollout, the best of up to ``--repeats`` full
rollouts, stopping early once ``--budget`` seconds are spent on a configuration.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from collections.abc import Callable

import torch

from neuromotor.plant import Arm, CompliantTendon, RigidTendon

TENDONS = {"rigid": RigidTendon, "compliant": CompliantTendon}
MODES = ("sim", "bptt")
DTYPES = {"float32": torch.float32, "float64": torch.float64}
EPISODE_S = 0.27
"""Length of the execution period, s (270 steps of 1 ms)."""


# --------------------------------------------------------------------------- timing
def best_time(
    run: Callable[[torch.Tensor], None],
    u: torch.Tensor,
    repeats: int,
    budget_s: float,
    warmup_steps: int = 20,
) -> tuple[float, float]:
    """Best wall-clock time of ``run(u)`` and the warm-up time, s.

    One warm-up call on the first ``warmup_steps`` steps of ``u`` (allocator, compilation), then
    up to ``repeats`` timed calls on all of ``u``, stopping early once ``budget_s`` is spent
    (at least one timed call).
    """
    t0 = time.perf_counter()
    run(u[:warmup_steps])
    warmup_s = time.perf_counter() - t0
    best, spent = math.inf, 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        run(u)
        dt = time.perf_counter() - t0
        best, spent = min(best, dt), spent + dt
        if spent >= budget_s:
            break
    return best, warmup_s


def _inputs(batch: int, steps: int, dtype: torch.dtype, seed: int = 0):
    """Start postures inside the joint range and excitations in [0, 0.5], fixed by ``seed``."""
    g = torch.Generator().manual_seed(seed)
    lo = torch.tensor([0.3, 0.3], dtype=torch.float64)
    hi = torch.tensor([1.5, 1.8], dtype=torch.float64)
    q0 = (lo + (hi - lo) * torch.rand(batch, 2, generator=g, dtype=torch.float64)).to(dtype)
    u = (0.5 * torch.rand(steps, batch, 9, generator=g, dtype=torch.float64)).to(dtype)
    return q0, u


def arm_has_compile() -> bool:
    """Whether ``Arm`` offers its own ``compile`` (a compiled rollout path)."""
    return getattr(Arm, "compile", None) not in (None, torch.nn.Module.compile)


def make_arm(
    tendon: str,
    dtype: torch.dtype,
    compile: bool,
    chunk_steps: int,
    cpp_wrapper: bool = False,
    layout: str = "batch-first",
) -> Arm:
    """The arm to time; ``compile`` switches on ``Arm.compile(chunk_steps)``, ``cpp_wrapper``
    asks Inductor for a C++ (instead of Python) wrapper around the compiled kernels, ``layout``
    picks the compiled step's tensor layout (both tendon models)."""
    arm = Arm(tendon=TENDONS[tendon]()).to(dtype)
    if compile:
        arm.compile(chunk_steps=chunk_steps, cpp_wrapper=cpp_wrapper, layout=layout)
    return arm


def time_arm(
    arm: Arm, mode: str, batch: int, steps: int, repeats: int, budget_s: float, warmup_steps: int
) -> tuple[float, float]:
    """Rollout steps per second of ``arm`` in ``mode`` ("sim" or "bptt") at ``batch``, and the
    warm-up time (compilation, for a compiled arm), s."""
    dtype = next((b.dtype for b in arm.buffers() if b.is_floating_point()), torch.float32)
    q0, u = _inputs(batch, steps, dtype)
    with torch.no_grad():
        state0 = arm.rest_state(q0, 0.05)

    def run(u):
        if mode == "sim":
            with torch.no_grad():
                arm.rollout(state0, u, record=False)
            return
        v = u.detach().requires_grad_(True)
        final = arm.rollout(state0, v, record=False)
        (final.q.square().sum() + final.qd.square().sum()).backward()

    best, warmup_s = best_time(run, u, repeats, budget_s, warmup_steps)
    return steps / best, warmup_s


# --------------------------------------------------------------------------- MotorNet
def time_motornet(mode: str, batch: int, steps: int, repeats: int, budget_s: float) -> float | None:
    """Steps per second of MotorNet's ``RigidTendonArm26`` (Thelen muscle, 1 ms, float32)."""
    try:
        import motornet as mn
    except ImportError:
        return None
    effector = mn.effector.RigidTendonArm26(
        muscle=mn.muscle.RigidTendonHillMuscleThelen(), timestep=1e-3
    )
    q0, u6 = _inputs(batch, steps, torch.float32)
    u6 = u6[..., :6].contiguous()

    def run(u):
        v = u if mode == "sim" else u.detach().requires_grad_(True)
        with torch.set_grad_enabled(mode == "bptt"):
            effector.reset(options={"batch_size": batch, "joint_state": q0})
            for t in range(v.shape[0]):
                effector.step(v[t])
            if mode == "bptt":
                effector.states["joint"].square().sum().backward()

    return steps / best_time(run, u6, repeats, budget_s)[0]


# --------------------------------------------------------------------------- OpenSim
def time_opensim(accuracy: float, repeats: int) -> float | None:
    """Seconds for one 0.27 s forward simulation of the reduced OpenSim model, or None.

    The episode: q0 = (40, 60) deg at rest, every activation 0.05, fibres equilibrated, constant
    excitation 0.1 on all muscles, RungeKuttaMerson at ``accuracy``; model loading and
    ``initSystem`` are set-up and not timed.
    """
    try:
        import opensim as osim
    except ImportError:
        return None
    from neuromotor.plant.data import data_path

    osim.Logger.removeFileSink()  # OpenSim would append to an opensim.log file
    osim.Logger.setLevelString("error")
    model = osim.Model(str(data_path("mobl41_2dof_9musc_thelen.osim")))
    muscles = model.getMuscles()
    controller = osim.PrescribedController()
    for i in range(muscles.getSize()):
        controller.addActuator(muscles.get(i))
        controller.prescribeControlForActuator(muscles.get(i).getName(), osim.Constant(0.1))
    model.addController(controller)
    model.initSystem()
    coords = model.getCoordinateSet()
    first = osim.StdVectorInt()
    first.append(0)

    def episode():
        state = model.initializeState()
        coords.get("shoulder_elv").setValue(state, math.radians(40.0), False)
        coords.get("elbow_flexion").setValue(state, math.radians(60.0), False)
        constraints = model.getConstraintSet()
        for i in range(constraints.getSize()):
            c = osim.CoordinateCouplerConstraint.safeDownCast(constraints.get(i))
            if c is not None:  # dependent coordinates exactly on their couplers
                x = osim.Vector(
                    1, coords.get(c.getIndependentCoordinateNames().get(0)).getValue(state)
                )
                coords.get(c.getDependentCoordinateName()).setValue(
                    state, c.getFunction().calcValue(x), False
                )
        for i in range(muscles.getSize()):
            muscles.get(i).setActivation(state, 0.05)
        model.equilibrateMuscles(state)
        manager = osim.Manager(model)
        manager.setIntegratorMethod(osim.Manager.IntegratorMethod_RungeKuttaMerson)
        manager.setIntegratorAccuracy(accuracy)
        state.setTime(0.0)
        manager.initialize(state)
        manager.integrate(EPISODE_S)

    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        episode()
        best = min(best, time.perf_counter() - t0)
    return best


# --------------------------------------------------------------------------- driver
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--batches", type=int, nargs="+", default=[1, 64, 1024])
    p.add_argument("--tendons", nargs="+", choices=list(TENDONS), default=list(TENDONS))
    p.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES))
    p.add_argument("--steps", type=int, default=270, help="rollout length (default 270)")
    p.add_argument("--dtype", choices=list(DTYPES), default="float32")
    p.add_argument("--compile", action="store_true", help="use Arm.compile() where offered")
    p.add_argument("--chunk-steps", type=int, default=1, help="steps per compiled call")
    p.add_argument(
        "--cpp-wrapper",
        action="store_true",
        help="with --compile: Inductor's C++ wrapper (less per-call overhead, longer compile)",
    )
    p.add_argument(
        "--layout",
        choices=["batch-first", "batch-last"],
        default="batch-first",
        help="with --compile: tensor layout of the compiled step",
    )
    p.add_argument(
        "--fast",
        action="store_true",
        help="compile each batch with plant.arm.fast_compile_options (what train/generalize use)",
    )
    p.add_argument(
        "--figure",
        metavar="PNG",
        help="plot sample-steps/s against batch from this run and any --figure-json files",
    )
    p.add_argument(
        "--figure-json",
        nargs="*",
        default=[],
        metavar="JSON",
        help="earlier --json outputs to draw in the same figure (e.g. the eager run)",
    )
    p.add_argument("--repeats", type=int, default=3, help="timed rollouts, best kept")
    p.add_argument(
        "--budget", type=float, default=3.0, help="seconds of timed rollouts per configuration"
    )
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: as is)")
    p.add_argument("--no-motornet", action="store_true", help="skip MotorNet even if present")
    p.add_argument("--no-opensim", action="store_true", help="skip OpenSim even if present")
    p.add_argument("--opensim-accuracy", type=float, default=1e-5, help="integrator accuracy")
    p.add_argument("--opensim-repeats", type=int, default=1, help="timed OpenSim episodes")
    p.add_argument("--json", metavar="PATH", help="write the results as JSON")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    for name in ("steps", "repeats", "opensim_repeats", "chunk_steps"):
        if getattr(args, name) < 1:
            flag = name.replace("_", "-")
            raise SystemExit(f"--{flag} must be >= 1, got {getattr(args, name)}")
    if any(b < 1 for b in args.batches):
        raise SystemExit(f"--batches must be >= 1, got {args.batches}")
    if args.threads is not None:
        if args.threads < 1:
            raise SystemExit(f"--threads must be >= 1, got {args.threads}")
        torch.set_num_threads(args.threads)
    dtype = DTYPES[args.dtype]
    compile = args.compile or args.fast
    if compile and not arm_has_compile():
        print("note: this Arm has no compiled path (Arm.compile); --compile ignored, eager")
        compile = False

    # the warm-up must cover a compiled chunk, so that compilation is not timed
    warmup = max(20, args.chunk_steps) if compile else 20
    threads = torch.get_num_threads()
    if (args.cpp_wrapper or args.layout != "batch-first") and not compile:
        raise SystemExit("--cpp-wrapper and --layout need --compile")
    path = f"compiled, chunk_steps={args.chunk_steps}" if compile else "eager"
    path += ", C++ wrapper" if compile and args.cpp_wrapper else ""
    path += f", {args.layout}" if compile else ""
    if args.fast:
        path = "compiled with fast_compile_options(batch) per batch"
    print(f"torch {torch.__version__}, {threads} thread(s), {args.dtype}, {path}")
    print(
        f"machine: {platform.platform()}; processor: {platform.processor() or platform.machine()}"
        f"; CPUs: {os.cpu_count()}; Python {platform.python_version()}"
    )
    print(
        f"rollout: {args.steps} steps of 1 ms; best of <= {args.repeats} after a warm-up, "
        f"<= {args.budget:g} s per configuration\n"
    )

    have_motornet = not args.no_motornet and time_motornet("sim", 1, 2, 1, 0.0) is not None
    results, motornet = [], {}
    head = (
        f"{'tendon':<10}{'mode':<6}{'batch':>7}{'steps/s':>12}{'sample-steps/s':>16}{'ms/step':>10}"
    )
    print(head)
    for tendon in args.tendons:
        arm = make_arm(tendon, dtype, compile, args.chunk_steps, args.cpp_wrapper, args.layout)
        for mode in args.modes:
            for batch in args.batches:
                if args.fast:
                    from neuromotor.plant.arm import fast_compile_options

                    opts = fast_compile_options(batch, requires_grad=mode == "bptt")
                    arm = Arm(tendon=TENDONS[tendon]()).to(dtype).compile(**opts)
                    warmup = max(20, opts["chunk_steps"])
                if compile:  # fresh compile caches: each configuration compiles in its warm-up
                    torch._dynamo.reset()  # instead of sharing dynamo's recompile limit (8)
                sps, warmup_s = time_arm(
                    arm, mode, batch, args.steps, args.repeats, args.budget, warmup
                )
                results.append({"tendon": tendon, "mode": mode, "batch": batch, "steps_per_s": sps})
                if args.fast:
                    results[-1]["options"] = {k: v for k, v in opts.items()}
                extra = f"  (warm-up {warmup_s:.1f} s)" if compile else ""
                print(
                    f"{tendon:<10}{mode:<6}{batch:>7}{sps:>12.4g}{batch * sps:>16.4g}"
                    f"{1e3 / sps:>10.3f}{extra}",
                    flush=True,
                )
                if have_motornet and tendon == "rigid":  # right after ours: same machine load
                    motornet[mode, batch] = time_motornet(
                        mode, batch, args.steps, args.repeats, args.budget
                    )

    if not args.no_motornet:
        print()
        _compare_motornet(results, motornet, have_motornet, args)
    if not args.no_opensim:
        print()
        _compare_opensim(results, args)

    label = "eager" if not compile else ("fast paths" if args.fast else path)
    doc = {
        "torch": torch.__version__,
        "threads": threads,
        "machine": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "path": label,
        "results": results,
        "motornet": [
            {"mode": m, "batch": b, "steps_per_s": v} for (m, b), v in motornet.items() if v
        ],
    }
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(doc, fh, indent=2)
            fh.write("\n")
        print(f"\nwrote {args.json}")
    if args.figure:
        others = []
        for f in args.figure_json:
            with open(f) as fh:
                others.append(json.load(fh))
        plot_throughput([doc, *others], args.figure)
        print(f"wrote {args.figure}")
    return 0


def plot_throughput(docs: list[dict], path: str) -> None:
    """Sample-steps/s against batch size (rigid tendon, ``sim``): each run's path, and MotorNet
    from the runs that timed it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for doc in docs:
        rows = sorted(
            (r["batch"], r["batch"] * r["steps_per_s"])
            for r in doc["results"]
            if r["tendon"] == "rigid" and r["mode"] == "sim"
        )
        if rows:
            ax.plot(*zip(*rows, strict=True), "o-", label=f"neuromotor, {doc['path']}")
        mn = sorted(
            (r["batch"], r["batch"] * r["steps_per_s"])
            for r in doc.get("motornet", [])
            if r["mode"] == "sim"
        )
        if mn:
            ax.plot(*zip(*mn, strict=True), "s--", color="gray", alpha=0.7,
                    label=f"MotorNet 0.3.0 (timed with the {doc['path']} run)")  # fmt: skip
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("batch (arms stepped together)")
    ax.set_ylabel("sample-steps per second")
    d = docs[0]
    ax.set_title(f"Rigid-tendon arm, no gradient, {d['threads']} thread, torch {d['torch']}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _compare_motornet(results: list[dict], motornet: dict, installed: bool, args) -> None:
    if not installed:
        print("MotorNet: not installed (pip install motornet, in a separate environment); skipped")
        return
    if not motornet:
        print("MotorNet: not compared (no rigid-tendon results in this run)")
        return
    import motornet as mn

    print(f"MotorNet {mn.__version__} RigidTendonArm26 (Thelen, float32) vs the rigid arm:")
    if args.dtype != "float32":
        print(f"  note: the arm runs in {args.dtype}, MotorNet in float32")
    print(f"{'mode':<6}{'batch':>7}{'motornet steps/s':>18}{'ours/motornet':>15}")
    for r in results:
        if r["tendon"] == "rigid":
            theirs = motornet[r["mode"], r["batch"]]
            ratio = r["steps_per_s"] / theirs
            print(f"{r['mode']:<6}{r['batch']:>7}{theirs:>18.4g}{ratio:>15.2f}")
    print("  targets (rigid, sim): >= 5x at batch 1, >= 2x at batch 1024")


def _compare_opensim(results: list[dict], args) -> None:
    ours = [r for r in results if r["mode"] == "sim" and r["batch"] == 1]
    if not ours:
        print("OpenSim: not compared (no batch-1 'sim' results in this run)")
        return
    t_osim = time_opensim(args.opensim_accuracy, args.opensim_repeats)
    if t_osim is None:
        print("OpenSim: not installed (pip install opensim); skipped")
        return
    print(
        f"OpenSim: {t_osim:.3f} s per {EPISODE_S} s episode (reduced model, RungeKuttaMerson, "
        f"accuracy {args.opensim_accuracy:g}, compliant tendons)"
    )
    for r in ours:
        t_ours = EPISODE_S / 1e-3 / r["steps_per_s"]  # 270 steps of 1 ms
        print(
            f"  {r['tendon']:<10} batch 1: {t_ours * 1e3:.1f} ms per episode, "
            f"OpenSim / ours = {t_osim / t_ours:.3g}"
        )
    print("  target (rigid): >= 50")


if __name__ == "__main__":
    sys.exit(main())
