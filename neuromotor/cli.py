"""The ``neuromotor`` command line. Degrees and millimetres here; SI inside.

Every bad input exits with status 2 and one line on stderr naming the value and what is allowed:
the library raises ``ValueError`` for bad input, and ``main`` prints its message (so the commands
need no handlers of their own).
"""

from __future__ import annotations

import argparse
import math
import sys

__all__ = ["main"]


class CLIError(Exception):
    """A user error: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, not usage + message
        raise CLIError(message)


def _float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def _excitation(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return name.strip(), _float(value)


# ---------------------------------------------------------------------------- simulate
def _add_simulate(sub) -> None:
    p = sub.add_parser("simulate", help="one forward simulation from excitations to a CSV")
    p.add_argument(
        "--excitation",
        action="append",
        type=_excitation,
        default=[],
        metavar="NAME=VALUE",
        help="constant excitation of one muscle in [0, 1] (repeatable; unnamed muscles get 0)",
    )
    p.add_argument("--excitations-csv", metavar="PATH", help="time-varying excitations CSV")
    p.add_argument("--q0", nargs=2, type=_float, default=[40.0, 60.0], metavar=("SH_DEG", "EL_DEG"))
    p.add_argument(
        "--qd0", nargs=2, type=_float, default=[0.0, 0.0], metavar=("SH_DEGPS", "EL_DEGPS")
    )
    p.add_argument("--a0", type=_float, default=0.05, help="initial activation of every muscle")
    p.add_argument("--duration", type=_float, default=0.3, help="simulated time, s")
    p.add_argument("--dt", type=_float, default=1e-3, help="step, s")
    p.add_argument("--report-every", type=_float, default=2e-3, help="output interval, s")
    p.add_argument("--tendon", choices=["rigid", "compliant"], default="compliant")
    p.add_argument(
        "--integrator", choices=["semi-implicit-euler", "rk4"], default="semi-implicit-euler"
    )
    p.add_argument("--substeps", type=int, default=None, help="integrator steps per dt")
    p.add_argument("--out", default="simulation.csv", metavar="PATH")
    p.add_argument("--plot", metavar="PNG")
    p.set_defaults(func=_run_simulate)


def _run_simulate(args) -> None:
    from .plant import RK4, Arm, CompliantTendon, RigidTendon, SemiImplicitEuler
    from .simulation import (
        constant_excitations,
        read_excitations_csv,
        simulate,
        trajectory_table,
        write_table_csv,
    )
    from .units import DEG

    if args.excitation and args.excitations_csv:
        raise CLIError("use either --excitation or --excitations-csv, not both")
    if not args.dt > 0:
        raise CLIError(f"--dt must be positive (s), got {args.dt}")
    if not args.duration > 0:
        raise CLIError(f"--duration must be positive (s), got {args.duration}")
    if args.substeps is not None and args.substeps < 1:
        raise CLIError(f"--substeps must be >= 1, got {args.substeps}")
    tendon = CompliantTendon() if args.tendon == "compliant" else RigidTendon()
    integrator = RK4() if args.integrator == "rk4" else SemiImplicitEuler()
    substeps = args.substeps or 1
    arm = Arm(tendon=tendon, integrator=integrator, dt=args.dt, substeps=substeps)
    lo, hi = arm.skeleton.limits.lower_rad, arm.skeleton.limits.upper_rad
    for j, (name, value) in enumerate(zip(("shoulder_elv", "elbow_flexion"), args.q0, strict=True)):
        if not (lo[j] / DEG - 1e-9 <= value <= hi[j] / DEG + 1e-9):
            raise CLIError(
                f"--q0 {name} = {value} deg is outside the joint range "
                f"[{lo[j] / DEG:g}, {hi[j] / DEG:g}] deg"
            )
    a_min = float(arm.muscles.minimum_activation.min())
    if not (a_min <= args.a0 <= 1):
        raise CLIError(f"--a0 must be in [{a_min:g}, 1], got {args.a0}")
    if args.excitations_csv:
        schedule = read_excitations_csv(args.excitations_csv, arm.muscle_names)
    else:
        schedule = constant_excitations(arm, dict(args.excitation))
    traj = simulate(
        arm,
        [v * DEG for v in args.q0],
        [v * DEG for v in args.qd0],
        args.a0,
        schedule,
        args.duration,
    )
    table = trajectory_table(traj, arm.muscle_names, args.report_every, args.dt)
    from pathlib import Path

    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    write_table_csv(table, args.out)
    print(f"wrote {args.out} ({len(table['time_s'])} rows, tendon={args.tendon})")
    if args.plot:
        from .plotting.simulation import plot_simulation

        Path(args.plot).parent.mkdir(parents=True, exist_ok=True)
        plot_simulation(table, arm.muscle_names, args.plot)
        print(f"wrote {args.plot}")


# ---------------------------------------------------------------------------- train
def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return value


def _add_train(sub) -> None:
    p = sub.add_parser("train", help="train the preparation network on center-out reaching")
    p.add_argument("--method", choices=["node-perturbation", "bptt", "subspace"], default=None)
    p.add_argument("--network", choices=["two-rnn", "one-rnn"], default=None)
    p.add_argument(
        "--task",
        choices=["paper", "human-like"],
        default=None,
        help="paper: the loss of eq. (32) alone (default); human-like: eq. (32) plus the "
        "trajectory costs TrajectoryCost() (finer settings: --set task.trajectory.KEY=VALUE)",
    )
    p.add_argument("--seed", type=_seed, default=None, help="seed (default 0)")
    p.add_argument("--episodes", type=_positive_int, default=None, help="episode budget")
    p.add_argument(
        "--config", metavar="JSON", help="a TrainingConfig as JSON (e.g. from --show-config)"
    )
    _add_set(p, "learner.lr=1e-3, task.radius_m=0.1, episodes=20000")
    p.add_argument(
        "--start-posture",
        nargs=2,
        type=_float,
        metavar=("SH_DEG", "EL_DEG"),
        help="start posture S: shoulder_elv and elbow_flexion, deg (default 50 90)",
    )
    p.add_argument(
        "--targets-file",
        metavar="CSV",
        help="train on these targets instead of the circle (x_m,y_m or angle_deg,radius_m)",
    )
    p.add_argument(
        "--show-config", action="store_true", help="print the resolved configuration and exit"
    )
    p.add_argument("--out", metavar="DIR", help="run directory (checkpoint, metrics, figures)")
    p.add_argument("--resume", metavar="DIR", help="continue the run in DIR")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_threads(p)
    _add_device(p)
    p.set_defaults(func=_run_train)


def _add_set(p, example: str) -> None:
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"override one setting by its dotted key (repeatable; e.g. {example}); values are "
        "JSON where they parse",
    )


def _add_threads(p) -> None:
    p.add_argument(
        "--threads",
        type=_positive_int,
        default=1,
        help="torch threads (default 1: the fastest on a 2-core CPU, and the same numbers on "
        "every machine)",
    )


def _add_device(p, what: str = "the rollouts and training") -> None:
    p.add_argument(
        "--device",
        default="cpu",
        help=f"torch device of {what}: cpu (default), cuda, cuda:1, mps; one that is not here "
        "is refused before any work starts",
    )


def _device(args):
    """``args.device`` checked against this machine (exit 2 naming it when it is not here)."""
    from .devices import resolve_device

    return resolve_device(args.device, name="--device")


def _set_threads(n: int) -> None:
    import torch

    torch.set_num_threads(n)


def _training_config(args):
    """The ``TrainingConfig`` a ``train`` command asks for (checked, nothing run)."""
    import json
    from pathlib import Path

    from .config import override
    from .training import TrainingConfig

    if args.config:
        path = Path(args.config)
        if not path.is_file():
            raise CLIError(f"--config {args.config!r}: no such file")
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise CLIError(f"--config {args.config!r} is not valid JSON: {exc}") from None
        config = TrainingConfig.from_dict(data)
        for flag in ("method", "network"):
            given = getattr(args, flag)
            if given is not None and given != getattr(config, flag):
                raise CLIError(
                    f"--{flag} {given} contradicts --config's {flag} {getattr(config, flag)!r}; "
                    "give one of them"
                )
    else:
        make = TrainingConfig.human_like if args.task == "human-like" else TrainingConfig.make
        config = make(args.method or "node-perturbation", args.network or "two-rnn")
    changes: dict = {}
    if args.task is not None and args.config:  # the named task replaces the file's costs
        from .task import CenterOutTask

        changes["task.trajectory"] = CenterOutTask.preset(args.task).trajectory
    if args.seed is not None:
        changes["seed"] = args.seed
    if args.episodes is not None:
        changes["episodes"] = args.episodes
    if args.start_posture is not None:
        from .units import DEG

        changes["task.start_posture_rad"] = [v * DEG for v in args.start_posture]
    config = override(config, changes)
    config = override(config, args.set)
    # the task is checked against the plant's kinematics now, before any work starts
    from .plant.kinematics import HandKinematics

    kinematics = HandKinematics()
    if args.targets_file:
        import torch

        task = config.task.bind(kinematics)
        targets = task.read_targets_csv(args.targets_file, dtype=torch.float64)
        config = override(config, {"task.targets_m": targets.tolist()})
    config.task.bind(kinematics)
    return config


def _run_train(args) -> None:
    import json

    from .training import TrainingInterrupted, load_config, train

    device = _device(args)
    if args.resume:
        if args.out and args.out != args.resume:
            raise CLIError("--resume DIR continues DIR; do not also give a different --out")
        given = (
            [
                f"--{k.replace('_', '-')}"
                for k in (
                    "method",
                    "network",
                    "task",
                    "seed",
                    "episodes",
                    "config",
                    "start_posture",
                )
                if getattr(args, k) is not None
            ]
            + (["--set"] if args.set else [])
            + (["--targets-file"] if args.targets_file else [])
        )
        if given:
            raise CLIError(
                f"--resume DIR continues DIR with its stored configuration; drop {', '.join(given)}"
            )
        config = load_config(args.resume)
        out, resume = args.resume, True
    else:
        config = _training_config(args)
        if args.show_config:
            print(json.dumps(config.to_dict(), indent=1))
            return
        if not args.out:
            raise CLIError("--out DIR is required (or --resume DIR)")
        out, resume = args.out, False
    if args.show_config:
        print(json.dumps(config.to_dict(), indent=1))
        return
    _set_threads(args.threads)
    from .trajectory import TrajectoryCost

    cost = config.task.trajectory
    task = "paper" if cost is None else "human-like" if cost == TrajectoryCost() else "custom"
    print(
        f"neuromotor train: method={config.method} network={config.network} task={task} "
        f"seed={config.seed} episodes={config.episodes} threads={args.threads} device={device}"
    )
    try:
        metrics = train(config, out, resume=resume, progress=not args.no_progress, device=device)
    except TrainingInterrupted as exc:
        print(f"interrupted: {exc}; resume with: neuromotor train --resume {out}")
        raise SystemExit(130) from None
    summary = {k: metrics[k] for k in ("seed", "episodes", "mean_error_mm", "wall_time_s")}
    print(json.dumps(summary))


def _add_evaluate(sub) -> None:
    p = sub.add_parser("evaluate", help="noise-free reaches of a trained network to new targets")
    p.add_argument("--checkpoint", required=True, metavar="DIR")
    p.add_argument("--targets-file", required=True, metavar="CSV")
    p.add_argument("--out", required=True, metavar="JSON")
    p.add_argument("--plot", metavar="PNG")
    _add_device(p, "the reaches")
    p.set_defaults(func=_run_evaluate)


def _run_evaluate(args) -> None:
    from .analysis.evaluation import evaluate

    result = evaluate(
        args.checkpoint, args.targets_file, args.out, figure=args.plot, device=_device(args)
    )
    n = len(result["final_error_mm"])
    print(f"wrote {args.out}: {n} targets, mean error {result['mean_error_mm']:.3f} mm")


# ---------------------------------------------------------------------------- exec-floor
def _add_exec_floor(sub) -> None:
    p = sub.add_parser(
        "exec-floor", help="best final error per target reachable by optimizing x_e(0) directly"
    )
    p.add_argument("--seed", type=_seed, default=0)
    p.add_argument("--init", choices=["default", "table2"], default="default")
    p.add_argument("--iterations", type=_positive_int, default=None)
    p.add_argument("--starts", type=_positive_int, default=1)
    p.add_argument("--out", required=True, metavar="JSON")
    _add_device(p, "the plant and the execution network")
    p.set_defaults(func=_run_exec_floor)


def _run_exec_floor(args) -> None:
    from .analysis.floor import run_exec_floor

    result = run_exec_floor(
        args.seed,
        args.out,
        init_name=args.init,
        iterations=args.iterations,
        starts=args.starts,
        device=_device(args),
    )
    print(
        f"wrote {args.out}: init={args.init} seed={args.seed} "
        f"mean floor {result['mean_error_mm']:.4f} mm ({result['wall_time_s']:.0f} s)"
    )


# ---------------------------------------------------------------------------- generalize
def _add_generalize(sub) -> None:
    p = sub.add_parser(
        "generalize", help="reach new targets from the latent space of learned initial states"
    )
    p.add_argument("--checkpoint", required=True, metavar="DIR")
    p.add_argument("--targets-file", required=True, metavar="CSV")
    p.add_argument(
        "--pipeline",
        choices=["default", "paper", "paper-bounded"],
        default="default",
        help="named settings the other flags change: the defaults, or the paper's pipeline "
        "(rho 2, eqs. 22-23 over the learned states, CMA-ES in the whole plane; "
        "paper-bounded: inside the learned coordinates' box)",
    )
    p.add_argument("--method", choices=["cmaes", "gradient", "zero-shot"], default=None)
    p.add_argument("--init", choices=["library", "idw", "mean", "random"], default=None)
    p.add_argument(
        "--library",
        metavar="PATH",
        help="initial-state library file: loaded if it exists (it must belong to this run and "
        "latent space), else built; extended with the solved targets and saved",
    )
    p.add_argument(
        "--sweep",
        type=_count_arg,
        default=None,
        metavar="N",
        help="points of the library's sweep of the search box (when a library is built)",
    )
    p.add_argument("--iterations", type=_positive_int, default=None)
    p.add_argument("--popsize", type=_positive_int, default=None)
    p.add_argument("--latent-dim", type=_positive_int, default=None)
    p.add_argument(
        "--basis", default=None, help="learned targets spanning the space: all, A,C,E,G or B,D,F,H"
    )
    p.add_argument("--sigma0", type=_float, default=None)
    p.add_argument(
        "--search-margin",
        type=_margin,
        default=argparse.SUPPRESS,
        metavar="M",
        help="search inside the learned coordinates' box widened by M of its range per axis "
        "(default 0.25); 'none' for the whole space",
    )
    p.add_argument("--seed", type=_seed, default=None)
    _add_set(p, "prediction=idw, neighbours=4, jacobian=forward, grow=false")
    p.add_argument(
        "--no-figures", action="store_true", help="write results.json and reaches.pt only"
    )
    p.add_argument(
        "--aot-plant",
        action="store_true",
        help="roll out with the plant compiled ahead of time for the batch of the targets "
        "(built once, minutes; loaded in milliseconds later)",
    )
    p.add_argument(
        "--fresh-sweep",
        action="store_true",
        help="roll the library's sweep out again instead of reading the one kept with the run "
        "(CHECKPOINT/sweeps/), and keep nothing",
    )
    p.add_argument("--out", required=True, metavar="DIR")
    _add_threads(p)
    _add_device(p, "the candidate rollouts")
    p.set_defaults(func=_run_generalize)


def _count_arg(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return value


def _margin(text: str) -> float | None:
    if text.strip().lower() == "none":
        return None
    value = _float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0 or 'none', got {text!r}")
    return value


def _generalize_settings(args):
    """The ``SearchSettings`` a ``generalize`` command asks for (checked, nothing run)."""
    from .config import override
    from .generalization.experiment import PIPELINES

    settings = PIPELINES[args.pipeline]()
    changes = {
        k: getattr(args, k)
        for k in ("method", "init", "sweep", "iterations", "popsize", "latent_dim", "basis",
                  "sigma0", "seed")
        if getattr(args, k, None) is not None
    }  # fmt: skip
    if hasattr(args, "search_margin"):
        changes["search_margin"] = args.search_margin
    settings = override(settings, changes)
    return override(settings, args.set)


def _run_generalize(args) -> None:
    from .generalization.experiment import generalize

    settings = _generalize_settings(args)
    device = _device(args)
    _set_threads(args.threads)
    result = generalize(
        args.checkpoint, args.targets_file, args.out, settings, library=args.library,
        figures=not args.no_figures, reuse_sweep=not args.fresh_sweep, device=device,
        compile_plant="aot" if args.aot_plant else None,
    )  # fmt: skip
    lib = f", library {result['library_size_after']} entries" if result["library_file"] else ""
    print(
        f"wrote {args.out}/results.json: {result['method']} from {result['init']}, "
        f"mean error {result['mean_error_mm']:.3f} mm, {result['rollouts_per_target']:.0f} "
        f"rollouts per target, {result['wall_time_s']:.1f} s (seed {result['seed']}{lib})"
    )


def _add_fault_tolerance(sub) -> None:
    p = sub.add_parser("fault-tolerance", help="observability-Gramian analysis (Sec. IV-C)")
    p.add_argument("--checkpoint", required=True, metavar="DIR")
    p.add_argument("--horizon", type=_float, default=None, help="finite Gramian horizon, s")
    p.add_argument(
        "--gramian",
        choices=["linearized", "trajectory"],
        default="linearized",
        help="the paper's uniform-slope Lyapunov Gramian, or one linearized along the reaches",
    )
    p.add_argument("--out", required=True, metavar="DIR")
    _add_device(p, "the noisy rollouts")
    p.set_defaults(func=_run_fault_tolerance)


def _run_fault_tolerance(args) -> None:
    from .analysis.fault_tolerance import fault_tolerance

    if args.horizon is not None and not args.horizon > 0:
        raise CLIError(f"--horizon must be positive (s), got {args.horizon}")
    result = fault_tolerance(
        args.checkpoint,
        args.out,
        horizon_s=args.horizon,
        gramian=args.gramian,
        device=_device(args),
    )
    rho = {k: round(v["rho"], 3) for k, v in result["spearman"].items()}
    print(f"wrote {args.out}/results.json: Spearman rho per noise norm {rho}")


# ---------------------------------------------------------------------------- reproduce
def _add_reproduce(sub) -> None:
    p = sub.add_parser("reproduce", help="every experiment of the paper's Section IV")
    p.add_argument(
        "--out", required=True, metavar="DIR", help="run directory (an old one continues)"
    )
    p.add_argument("--quick", action="store_true", help="reduced run (one seed, small budgets)")
    _add_device(p, "the runs (with cuda and local workers the runs train one by one here)")
    _add_set(p, "generalization.iterations=20, seeds=[0,1], learning.episodes=100000")
    _add_executor(p, "the training runs")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=_run_reproduce)


def _add_executor(p, what: str) -> None:
    p.add_argument(
        "--executor",
        choices=["local", "ray"],
        default="local",
        help=f"where {what} run: local worker processes (the default, no Ray needed), or one "
        "Ray task each (ray: needs the cluster extra)",
    )
    p.add_argument(
        "--address",
        metavar="ADDR",
        help="with --executor ray: an existing Ray cluster (head:6379, ray://head:10001, auto); "
        "default a local Ray instance sized to this machine",
    )


def _check_executor(args) -> None:
    if args.executor != "ray":
        if args.address is not None:
            raise CLIError(
                f"--address is for --executor ray (the executor is {args.executor!r}); add "
                f"--executor ray to run on the cluster at {args.address!r}"
            )
        return
    from .executors import require_ray

    try:
        require_ray()
    except ImportError as exc:
        raise CLIError(str(exc)) from None


def _run_reproduce(args) -> None:
    from .config import override
    from .reproduce import ReproduceSettings, reproduce
    from .training import TrainingInterrupted

    device = _device(args)
    _check_executor(args)
    settings = ReproduceSettings.quick() if args.quick else ReproduceSettings()
    settings = override(settings, args.set)
    try:
        reproduce(
            args.out,
            settings,
            device=device,
            executor=args.executor,
            address=args.address,
            progress=not args.no_progress,
        )
    except TrainingInterrupted as exc:
        print(f"interrupted: {exc}; continue with the same command")
        raise SystemExit(130) from None
    except KeyboardInterrupt:  # while waiting for the workers: they wrote their checkpoints
        print("interrupted; continue with the same command")
        raise SystemExit(130) from None


# ---------------------------------------------------------------------------- sweep
def _add_sweep(sub) -> None:
    p = sub.add_parser(
        "sweep",
        help="one training run per combination of seeds and settings (local worker processes, "
        "or Ray tasks with --executor ray)",
    )
    p.add_argument(
        "--seeds", default="0", metavar="SEEDS", help="seeds: 0-9, 0,2,5 or 0-3,10 (default 0)"
    )
    _add_set(p, "episodes=20000, learner.step.lr=3e-3")
    p.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        help="vary one setting over these values (repeatable: every combination runs, with "
        "every seed); values are read as by --set, commas inside [...] stay in the value",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="sweep directory (continued)")
    _add_executor(p, "the runs")
    _add_device(p, "the runs (under Ray: cpu or cuda, Ray assigns each run its GPU)")
    p.add_argument(
        "--gpus-per-run",
        type=_float,
        default=None,
        metavar="F",
        help="with --device cuda under Ray: the share of a GPU each run takes (default 1; "
        "0.25 packs four runs on each GPU)",
    )
    p.add_argument(
        "--workers",
        type=_positive_int,
        default=None,
        help="with --executor local: worker processes (default the CPU count)",
    )
    p.add_argument("--dry-run", action="store_true", help="list the runs (all checked) and exit")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_run_sweep)


def _run_sweep(args) -> None:
    from .config import override, parse_assignment
    from .sweep import parse_grid, parse_seeds, plan, sweep
    from .training import TrainingConfig

    seeds = parse_seeds(args.seeds)
    grid = [parse_grid(g) for g in args.grid]
    set_keys = {parse_assignment(a)[0] for a in args.set}
    if "seed" in set_keys:
        raise CLIError("--set seed=...: give the seeds with --seeds")
    both = sorted(set_keys & {a.key for a in grid})
    if both:
        raise CLIError(f"{', '.join(both)} is given by both --set and --grid; keep one")
    if args.executor == "local" and args.gpus_per_run is not None:
        raise CLIError("--gpus-per-run is for --executor ray")
    if args.executor == "ray" and args.workers is not None:
        raise CLIError("--workers is for --executor local; Ray sizes itself to the machine")
    base = override(TrainingConfig.make(), args.set)
    runs = plan(base, seeds, grid)  # every run's configuration checked before anything else
    if args.dry_run:
        for r in runs:
            print(r.name)
        print(f"{len(runs)} runs")
        return
    if args.executor == "local" or args.address is None:
        _device(args)  # the device must be here (with --address: on the cluster's nodes)
    _check_executor(args)
    try:
        summary = sweep(
            args.out,
            base,
            seeds,
            grid,
            executor=args.executor,
            address=args.address,
            device=args.device,
            gpus_per_run=args.gpus_per_run,
            workers=args.workers,
            progress=not args.no_progress,
        )
    except KeyboardInterrupt:
        print(f"interrupted; run the same command again to continue ({args.out}/sweep.md)")
        raise SystemExit(130) from None
    n = len(summary["runs"])
    print(
        f"wrote {args.out}/sweep.md: {summary['finished']} of {n} runs finished, "
        f"{summary['failed']} failed ({summary['wall_time_s']:.0f} s)"
    )
    if summary["failed"]:
        raise SystemExit(1)


# ---------------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand."""
    parser = _Parser(prog="neuromotor", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _add_simulate(sub)
    _add_train(sub)
    _add_evaluate(sub)
    _add_exec_floor(sub)
    _add_generalize(sub)
    _add_fault_tolerance(sub)
    _add_reproduce(sub)
    _add_sweep(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``neuromotor`` command."""
    try:
        args = build_parser().parse_args(argv)
        args.func(args)
    except (CLIError, ValueError) as exc:
        print(f"neuromotor: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
