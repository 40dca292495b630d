"""Training the preparation network: configuration, the loop, checkpoints, metrics and figures.

``train(config, out_dir)`` builds the plant, the task (targets A-H), the execution network
(``ExecutionRNN(config.exec_init, generator=config.seed)``, the network that ``exec-floor --seed``
measures) and the preparation network, then runs the learner (node perturbation or BPTT) until
``config.episodes`` episodes are spent. One episode is one rollout of one target, noise-free
baseline rollouts included; the noise-free evaluations every ``eval_every`` episodes are not
counted (they do not feed the learner).

Files in ``out_dir``: ``checkpoint.pt`` (weights, learner state: optimizer, baselines and the noise
generator, the configuration, the episode counter and the curves), ``metrics.json``,
``fig4_learning.png`` (loss curves and the final reaches, Fig. 4) and ``fig5_potentials.png``
(membrane potentials through preparation and execution for targets A, C, E, G, Fig. 5).

Determinism and resuming: all randomness is drawn from the learner's ``torch.Generator`` (saved
in the checkpoint) and schedules depend only on the episode counter, so a run interrupted (SIGINT
or SIGTERM: the checkpoint is written after the current update, then ``TrainingInterrupted`` is
raised) and resumed with ``train(config, out_dir, resume=True)`` ends with the same weights, bit
for bit, as an uninterrupted run on the same machine and thread count.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .config import decode, encode, register
from .learning.bptt import BPTT, BPTTConfig
from .learning.node_perturbation import (
    AdamStep,
    NodePerturbation,
    NodePerturbationConfig,
    NoiseFreeBaseline,
    PlainStep,
    RunningBaseline,
)
from .learning.subspace import SubspaceConfig, SubspacePerturbation
from .networks import ExecutionInit, ExecutionRNN, OneRNN, PreparationInit, PreparationRNN
from .plant.arm import Arm, fast_compile_options
from .plant.muscle import CompliantTendon, RigidTendon
from .rollout import Reacher
from .task import CenterOutTask

__all__ = [
    "TrainingConfig",
    "TrainingInterrupted",
    "Setup",
    "build",
    "train",
    "load_checkpoint",
    "load_config",
    "load_trained",
    "noise_free_evaluation",
    "reach_evaluation",
]

CHECKPOINT = "checkpoint.pt"
METRICS = "metrics.json"
_FORMAT = "neuromotor-train-1"
NETWORKS = ("two-rnn", "one-rnn")
for _cls in (
    NodePerturbationConfig,
    BPTTConfig,
    SubspaceConfig,
    AdamStep,
    PlainStep,
    NoiseFreeBaseline,
    RunningBaseline,
    ExecutionInit,
    PreparationInit,
):
    register(_cls)


BPTT_EPISODES = 16_000
"""Budget of ``TrainingConfig.make("bptt")``, episodes (2 000 updates of the 8 targets)."""
BPTT_EVAL_EVERY = 80
"""Episodes between the noise-free evaluations of ``TrainingConfig.make("bptt")`` (10 updates)."""
SUBSPACE_EPISODES = 120_000
"""Budget of ``TrainingConfig.make("subspace")``, episodes."""
SUBSPACE_EVAL_EVERY = 2_000
"""Episodes between the noise-free evaluations of ``TrainingConfig.make("subspace")``."""
METHODS = ("node-perturbation", "bptt", "subspace")
"""The learners ``TrainingConfig.make`` and ``neuromotor train --method`` know."""
_LEARNERS = (NodePerturbationConfig, BPTTConfig, SubspaceConfig)


def _int(name: str, v, minimum: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {v!r}")
    return v


@register
@dataclass(frozen=True)
class TrainingConfig:
    """Everything a training run depends on (serialized to JSON in the checkpoint and metrics).

    Attributes:
        learner: ``NodePerturbationConfig(...)`` (``NodePerturbationConfig.default()``, the
            tuned batched rule, by default) or ``BPTTConfig(...)``.
        network: ``"two-rnn"`` (preparation + fixed execution network) or ``"one-rnn"``
            (``OneRNN``: one recurrent matrix for both stages, Sec. IV-A-4).
        seed: seeds the execution network (``generator=seed``), the preparation network and the
            learner's noise (independent streams derived from the seed).
        episodes: budget, rollouts of one target each.
        eval_every: episodes between noise-free evaluations of the 8 targets.
        checkpoint_every: episodes between checkpoints (None: only at the end and on a signal).
        stop_at_error_mm: stop early once a noise-free evaluation has a mean error at or below
            this, mm (None: spend the whole budget).
        exec_init: execution-network initialization (``ExecutionInit.default()`` when the config
            is made, recorded by value).
        prep_init: preparation-network initialization (``PreparationInit.default()``: Table I
            with b_p ~ U(-0.1, 0.1); ``PreparationInit.table1()`` is Table I as written).
        noise_in_drive: node noise inside the dt/tau factor (True) or eq. (12) as written.
        compliant_tendon: plant with compliant tendons (slower) instead of rigid ones.
        floor_iterations: Levenberg-Marquardt iterations of the execution-network floor near
            the learned states, recorded as ``exec_floor_mm`` in the metrics: each target's
            ``x_e(0)`` is optimized directly through the plant, starting from the learned one
            (``floor.optimize_initial_states``; 0 skips it): the error the fixed execution
            network allows near what was learned.
        compile_plant: compile the plant for the learner's rollouts with the fastest measured
            options for its batch (``plant.arm.fast_compile_options``: batch-last for node
            perturbation's 520 episodes, batch-first for BPTT's 8). The first compilation takes
            tens of seconds, later processes load it from the cache (``plant/compile_cache.py``)
            in seconds; falls back to eager mode on failure.
        task: the task (an unbound ``CenterOutTask``: start posture, targets, loss weights),
            bound to the plant's kinematics by ``build``; every command that loads the run
            rebuilds the same task from it.
        n_neurons: N, the number of neurons of the preparation and the execution network (200,
            the paper's); the node-perturbation noise has N dimensions per step.
    """

    learner: NodePerturbationConfig | BPTTConfig | SubspaceConfig = field(
        default_factory=NodePerturbationConfig.default
    )
    network: str = "two-rnn"
    seed: int = 0
    episodes: int = 420_000
    eval_every: int = 5_000
    checkpoint_every: int | None = 20_000
    stop_at_error_mm: float | None = None
    exec_init: ExecutionInit = field(default_factory=ExecutionInit.default)
    prep_init: PreparationInit = field(default_factory=PreparationInit.default)
    noise_in_drive: bool = True
    compliant_tendon: bool = False
    floor_iterations: int = 5
    compile_plant: bool = True
    task: CenterOutTask = field(default_factory=CenterOutTask)
    n_neurons: int = 200

    def __post_init__(self) -> None:
        if not isinstance(self.learner, _LEARNERS):
            raise ValueError(
                "learner must be a NodePerturbationConfig, BPTTConfig or SubspaceConfig, got "
                f"{self.learner!r}"
            )
        if isinstance(self.learner, SubspaceConfig) and self.network != "two-rnn":
            raise ValueError(
                "the subspace learner needs network='two-rnn': a one-RNN's weights also drive "
                "the execution, whose credit a probe of x_e(0) does not assign"
            )
        if self.network not in NETWORKS:
            raise ValueError(f"network must be one of {NETWORKS}, got {self.network!r}")
        _int("seed", self.seed, 0)
        _int("episodes", self.episodes, 1)
        _int("eval_every", self.eval_every, 1)
        _int("floor_iterations", self.floor_iterations, 0)
        _int("n_neurons", self.n_neurons, 1)
        if self.checkpoint_every is not None:
            _int("checkpoint_every", self.checkpoint_every, 1)
        if self.stop_at_error_mm is not None and not (self.stop_at_error_mm > 0):
            raise ValueError(f"stop_at_error_mm must be positive, got {self.stop_at_error_mm!r}")
        if not isinstance(self.exec_init, ExecutionInit):
            raise ValueError(f"exec_init must be an ExecutionInit, got {self.exec_init!r}")
        if not isinstance(self.prep_init, PreparationInit):
            raise ValueError(f"prep_init must be a PreparationInit, got {self.prep_init!r}")
        for name in ("noise_in_drive", "compliant_tendon", "compile_plant"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        if not isinstance(self.task, CenterOutTask):
            raise ValueError(f"task must be a CenterOutTask, got {self.task!r}")
        if self.task.bound:  # the config holds the specification, not the plant's kinematics
            object.__setattr__(self, "task", dataclasses.replace(self.task, kinematics=None))

    @property
    def method(self) -> str:
        """``"node-perturbation"``, ``"bptt"`` or ``"subspace"``."""
        if isinstance(self.learner, BPTTConfig):
            return "bptt"
        return "subspace" if isinstance(self.learner, SubspaceConfig) else "node-perturbation"

    @classmethod
    def make(
        cls, method: str = "node-perturbation", network: str = "two-rnn", **changes
    ) -> TrainingConfig:
        """The default configuration of ``method`` (``"node-perturbation"`` or ``"bptt"``).

        Node perturbation: ``NodePerturbationConfig.default()`` and the field defaults (420 000
        episodes, evaluations every 5 000). BPTT: ``BPTTConfig.default()`` with a budget sized
        for it, ``BPTT_EPISODES`` episodes with evaluations every ``BPTT_EVAL_EVERY`` and a
        checkpoint every quarter of the budget. ``changes`` override any field.
        """
        if method == "node-perturbation":
            learner = NodePerturbationConfig.default()
        elif method == "bptt":
            learner = BPTTConfig.default()
            sized = {"episodes": BPTT_EPISODES, "eval_every": BPTT_EVAL_EVERY}
            changes = {**sized, "checkpoint_every": BPTT_EPISODES // 4, **changes}
        elif method == "subspace":
            learner = SubspaceConfig.default()
            sized = {"episodes": SUBSPACE_EPISODES, "eval_every": SUBSPACE_EVAL_EVERY}
            changes = {**sized, "checkpoint_every": SUBSPACE_EPISODES // 4, **changes}
        else:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        return cls(learner=changes.pop("learner", learner), network=network, **changes)

    @classmethod
    def human_like(
        cls, method: str = "node-perturbation", network: str = "two-rnn", **changes
    ) -> TrainingConfig:
        """``neuromotor train --task human-like``: ``make`` with the human-like task.

        The task adds the trajectory costs ``TrajectoryCost()`` to eq. (32)
        (``CenterOutTask.preset("human-like")``); ``changes`` as for ``make``.
        """
        task = changes.pop("task", CenterOutTask.preset("human-like"))
        return cls.make(method, network, task=task, **changes)

    def to_dict(self) -> dict:
        """JSON-ready dict; nested option objects carry their class name under ``"type"``."""
        return encode(self)

    @classmethod
    def from_dict(cls, d: dict) -> TrainingConfig:
        """Inverse of ``to_dict``; raises ValueError for unknown types or fields.

        Fields missing from ``d`` take their defaults (a checkpoint written before the task was
        part of the configuration loads with the default task).
        """
        if not isinstance(d, dict):
            raise ValueError(f"a training config must be a dict, got {type(d).__name__}")
        return decode(cls, d)


class TrainingInterrupted(Exception):
    """Raised by ``train`` after a SIGINT/SIGTERM, once the checkpoint is written.

    Attributes:
        out_dir: the run directory (resume with ``train(config, out_dir, resume=True)``).
        episodes: episodes done so far.
        signum: the signal received.
    """

    def __init__(self, out_dir: Path, episodes: int, signum: int) -> None:
        super().__init__(
            f"interrupted by signal {signum} after {episodes} episodes; checkpoint in "
            f"{out_dir / CHECKPOINT} (resume to continue)"
        )
        self.out_dir, self.episodes, self.signum = out_dir, episodes, signum

    def __reduce__(self):  # picklable, so that a worker process or a Ray task can raise it
        return (type(self), (self.out_dir, self.episodes, self.signum))


# ---------------------------------------------------------------------- building a run
@dataclass
class Setup:
    """The objects of a run: ``net`` is learned (a ``PreparationRNN`` or a ``OneRNN``)."""

    arm: Arm
    task: CenterOutTask
    exec_net: nn.Module
    net: nn.Module
    reacher: Reacher
    targets: torch.Tensor


def _stream_seed(seed: int, stream: int) -> int:
    return int(np.random.SeedSequence([seed, stream]).generate_state(1, np.uint64)[0] >> 1)


def _rollout_batch(learner, n_targets: int) -> int:
    """Episodes per plant rollout of a learner (one update's batch)."""
    if isinstance(learner, BPTTConfig):
        return learner.repeats * n_targets + learner.random_targets
    if isinstance(learner, SubspaceConfig):
        return learner.probes_per_target * n_targets
    if learner.sequential:
        return 1
    extra = n_targets if isinstance(learner.baseline, NoiseFreeBaseline) else 0
    return n_targets * learner.noise_draws + extra


def build(config: TrainingConfig, device: str | torch.device | None = None) -> Setup:
    """Plant, task, networks (initialized from the seed) and the reacher of a configuration.

    Args:
        config: the run's configuration.
        device: where the plant and the networks live (None: the CPU). The weights are drawn on
            the CPU and then moved, so a seed gives the same network on every device.
    """
    device = torch.device("cpu") if device is None else torch.device(device)
    arm = Arm(tendon=CompliantTendon() if config.compliant_tendon else RigidTendon()).to(device)
    task = config.task.bind(arm.kinematics)
    if config.compile_plant:  # the fastest measured path for the learner's rollouts
        batch = _rollout_batch(config.learner, len(task.target_names))
        # the fused BPTT differentiates with its own adjoint: its forward rollout is no-grad
        grad = config.method == "bptt" and config.learner.gradient == "autograd"
        arm.compile(**fast_compile_options(batch, requires_grad=grad))
    exec_net = ExecutionRNN(config.exec_init, generator=config.seed, n_neurons=config.n_neurons)
    prep = PreparationRNN(
        config.prep_init,
        generator=_stream_seed(config.seed, 1),
        n_neurons=config.n_neurons,
        noise_in_drive=config.noise_in_drive,
    )
    exec_net, prep = exec_net.to(device), prep.to(device)
    if config.network == "one-rnn":
        net = OneRNN.from_networks(prep, exec_net)
        reacher = Reacher(task, net, arm)
    else:
        net = prep
        reacher = Reacher(task, exec_net, arm)
    return Setup(arm, task, exec_net, net, reacher, task.targets(device=device))


def _learner(config: TrainingConfig, s: Setup):
    gen = torch.Generator().manual_seed(_stream_seed(config.seed, 2))
    if isinstance(config.learner, BPTTConfig):
        return BPTT(config.learner, s.net, s.reacher, s.targets, gen)
    if isinstance(config.learner, SubspaceConfig):
        return SubspacePerturbation(config.learner, s.net, s.reacher, s.targets, gen)
    return NodePerturbation(config.learner, s.net, s.reacher, s.targets, gen)


def noise_free_evaluation(s: Setup, targets: torch.Tensor | None = None) -> dict:
    """Noise-free reaches of ``targets`` (default A-H): losses, errors (mm), speeds, norms."""
    targets = s.targets if targets is None else targets.to(s.net.J_p)
    with torch.no_grad(), s.arm.eager():  # a few rollouts: not worth a compilation
        x0 = s.net.final_state(s.task.input(targets))
        o = s.reacher.outcome(x0, targets)
        loss, err, v = o.loss, o.error_mm, o.hand_vel
    out = {
        "loss": loss.tolist(),
        "final_error_mm": err.tolist(),
        "final_speed_mps": v.norm(dim=-1).tolist(),
        "mean_loss": float(loss.mean()),
        "mean_error_mm": float(err.mean()),
        "std_error_mm": float(err.std(unbiased=False)),
        "x0_mean_norm": float(x0.norm(dim=-1).mean()),
    }
    if o.trajectory_loss is not None:  # the task's trajectory terms (included in the loss)
        out["trajectory_loss"] = o.trajectory_loss.tolist()
        out["mean_trajectory_loss"] = float(o.trajectory_loss.mean())
    return out


def reach_evaluation(s: Setup, targets: torch.Tensor | None = None) -> dict:
    """The measures of the noise-free reaches of ``targets`` (default A-H), JSON-ready.

    ``analysis.reach``: per target ``linearity``, ``speed_profile_r2``, ``speed_peaks``,
    ``peak_speed_mps``, ``movement_time_s``, the means ``mean_linearity`` and
    ``mean_speed_profile_r2``, and ``reach_summary``.
    """
    from .analysis.reach import reach_measures

    targets = s.targets if targets is None else targets.to(s.net.J_p)
    with torch.no_grad(), s.arm.eager():
        x0 = s.net.final_state(s.task.input(targets))
        return reach_measures(s.reacher, x0, targets).metrics()


def _norms(net: nn.Module) -> dict:
    with torch.no_grad():
        return {
            "J_p_fro": float(net.J_p.norm()),
            "B_p_fro": float(net.B_p.norm()),
            "b_p_norm": float(net.b_p.norm()),
        }


# ---------------------------------------------------------------------- checkpoints
def load_checkpoint(out_dir: str | Path) -> tuple[TrainingConfig, dict]:
    """(config, raw checkpoint dict) from ``out_dir/checkpoint.pt``; ValueError if unusable."""
    path = Path(out_dir) / CHECKPOINT
    if not path.is_file():
        raise ValueError(f"no checkpoint at {str(path)!r}")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure means a corrupt file
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]  # one line for the CLI
        raise ValueError(f"checkpoint {str(path)!r} is corrupt or unreadable: {first}") from exc
    if not isinstance(ckpt, dict) or ckpt.get("format") != _FORMAT:
        raise ValueError(f"{str(path)!r} is not a neuromotor training checkpoint ({_FORMAT})")
    for key in ("config", "network", "learner", "loop"):
        if key not in ckpt:
            raise ValueError(f"checkpoint {str(path)!r} lacks {key!r}")
    return TrainingConfig.from_dict(ckpt["config"]), ckpt


def load_trained(checkpoint_dir: str | Path, device: str | torch.device | None = None):
    """The ``(config, training.Setup, raw checkpoint)`` of a run, its learned weights loaded.

    Args:
        checkpoint_dir: a training run directory (holds ``checkpoint.pt``).
        device: where the rebuilt plant and networks live (None: CPU).

    Raises:
        ValueError: missing, corrupt or mismatched checkpoint.
    """
    config, ckpt = load_checkpoint(checkpoint_dir)
    setup = build(dataclasses.replace(config, compile_plant=False), device)  # no compiling
    try:
        setup.net.load_state_dict(ckpt["network"], strict=True)
    except (RuntimeError, KeyError, TypeError) as exc:
        raise ValueError(
            f"weights in {str(Path(checkpoint_dir) / CHECKPOINT)!r} do not fit the network: {exc}"
        ) from exc
    return config, setup, ckpt


def load_config(out_dir: str | Path) -> TrainingConfig:
    """The configuration stored in ``out_dir/checkpoint.pt`` (for ``--resume DIR``)."""
    return load_checkpoint(out_dir)[0]


def _restore(ckpt: dict, s: Setup, learner, path: Path) -> dict:
    try:
        s.net.load_state_dict(ckpt["network"], strict=True)
    except (RuntimeError, KeyError, TypeError) as exc:
        raise ValueError(f"checkpoint {str(path)!r} weights do not fit the network: {exc}") from exc
    if ckpt["learner"] is None:
        raise ValueError(
            f"checkpoint {str(path)!r} holds weights only (a slimmed run): it can be evaluated "
            "and searched from, not resumed"
        )
    learner.load_state_dict(ckpt["learner"])
    return ckpt["loop"]


def _save(out_dir: Path, config: TrainingConfig, s: Setup, learner, loop: dict) -> None:
    ckpt = {
        "format": _FORMAT,
        "config": config.to_dict(),
        "network": s.net.state_dict(),
        "learner": learner.state_dict(),
        "loop": loop,
    }
    tmp = out_dir / (CHECKPOINT + ".tmp")
    torch.save(ckpt, tmp)
    os.replace(tmp, out_dir / CHECKPOINT)


def _config_diff(a: dict, b: dict, prefix: str = "") -> list[str]:
    out = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k), b.get(k)
        if isinstance(va, dict) and isinstance(vb, dict):
            out += _config_diff(va, vb, prefix + k + ".")
        elif va != vb:
            out.append(f"{prefix}{k}: checkpoint {vb!r}, given {va!r}")
    return out


# ---------------------------------------------------------------------- the loop
class _SignalFlag:
    """Records SIGINT/SIGTERM while installed; a second signal interrupts at once."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._old: dict = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame) -> None:
        if self.signum is not None:
            raise KeyboardInterrupt
        self.signum = signum

    def __exit__(self, *exc) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


def _new_loop() -> dict:
    return {
        "episodes": 0,
        "updates": 0,
        "next_eval": 0,
        "train_time_s": 0.0,
        "wall_time_s": 0.0,
        "eval_curve": [],
        "train_curve": [],
        "first_below_mm": {},
        "stopped_early": False,
    }


def train(
    config: TrainingConfig,
    out_dir: str | Path,
    resume: bool = False,
    *,
    progress: bool = True,
    callback=None,
    figures: bool = True,
    device: str | torch.device | None = None,
    bar_position: int | None = None,
) -> dict:
    """Train the preparation network of ``config``; write checkpoint, metrics and figures.

    Args:
        config: the run's configuration.
        out_dir: directory for ``checkpoint.pt``, ``metrics.json`` and the figures.
        resume: continue from ``out_dir/checkpoint.pt`` (its config must equal ``config``).
        progress: show a tqdm progress bar (noise-free mean error in its postfix).
        callback: called as ``callback(loop_state)`` after every update (tests, logging).
        figures: write the figures at the end.
        device: where the plant and networks run (None: CPU); not part of the config, so a run
            may be resumed on another device.
        bar_position: line of the progress bar (several runs in parallel processes).

    Returns:
        the metrics dict written to ``metrics.json``.

    Raises:
        TrainingInterrupted: after SIGINT/SIGTERM, once the checkpoint is saved.
        ValueError: bad config, an existing run without ``resume``, or an unusable checkpoint.
    """
    if not isinstance(config, TrainingConfig):
        raise ValueError(f"config must be a TrainingConfig, got {type(config).__name__}")
    out_dir = Path(out_dir)
    s = build(config, device)
    learner = _learner(config, s)
    if resume:
        stored, ckpt = load_checkpoint(out_dir)
        diff = _config_diff(config.to_dict(), stored.to_dict())
        if diff:
            raise ValueError("config differs from the checkpoint's: " + "; ".join(diff))
        loop = _restore(ckpt, s, learner, out_dir / CHECKPOINT)
    else:
        if (out_dir / CHECKPOINT).exists():
            raise ValueError(
                f"{str(out_dir / CHECKPOINT)!r} exists: resume it or choose another directory"
            )
        out_dir.mkdir(parents=True, exist_ok=True)
        loop = _new_loop()

    from tqdm import tqdm

    bar = tqdm(
        total=config.episodes,
        initial=min(loop["episodes"], config.episodes),
        unit="ep",
        disable=not progress,
        dynamic_ncols=True,
        desc=f"{config.method} {config.network} seed {config.seed}",
        position=bar_position,
    )
    loop.setdefault("rss_at_start_mib", _rss_mib())
    if s.targets.device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(s.targets.device)
    session_start = time.perf_counter()
    wall0 = loop["wall_time_s"]
    last_ckpt = loop["episodes"]
    with _SignalFlag() as flag:
        while True:
            finished = loop["episodes"] >= config.episodes
            evaluated = bool(loop["eval_curve"]) and (
                loop["eval_curve"][-1]["episode"] == loop["episodes"]
            )
            if loop["episodes"] >= loop["next_eval"] or (finished and not evaluated):
                _evaluate_into(loop, s, config, bar)
                loop["next_eval"] = loop["episodes"] + config.eval_every
            if finished or loop["stopped_early"]:
                break
            t0 = time.perf_counter()
            before = (loop["episodes"], wall0 + t0 - session_start, loop["train_time_s"])
            out = learner.step(loop["episodes"] / config.episodes)
            loop["train_time_s"] += time.perf_counter() - t0
            _record_update(loop, out, before)
            loop["episodes"] += out["episodes"]
            loop["updates"] += 1
            loop["train_curve"].append([loop["episodes"], out["loss"]])
            if out.get("reset"):  # AdamStep.divergence_ratio: back to the best weights
                loop.setdefault("resets", []).append(loop["episodes"])
            bar.update(min(out["episodes"], config.episodes - bar.n))
            if out.get("noise_free_error_mm") is not None:
                err = float(out["noise_free_error_mm"].mean())
                bar.set_postfix_str(f"err {err:.2f} mm (noise-free, before update)")
            loop["wall_time_s"] = wall0 + time.perf_counter() - session_start
            if callback is not None:
                callback(loop)
            every = config.checkpoint_every
            if every is not None and loop["episodes"] - last_ckpt >= every:
                _save(out_dir, config, s, learner, loop)
                last_ckpt = loop["episodes"]
            if flag.signum is not None:
                _save(out_dir, config, s, learner, loop)
                bar.close()
                raise TrainingInterrupted(out_dir, loop["episodes"], flag.signum)
        loop["wall_time_s"] = wall0 + time.perf_counter() - session_start
        _save(out_dir, config, s, learner, loop)
    bar.close()
    metrics = _metrics(config, s, loop)
    (out_dir / METRICS).write_text(json.dumps(metrics, indent=1))
    if figures:
        from .plotting.learning import write_training_figures

        write_training_figures(s, loop, out_dir)
    return metrics


THRESHOLDS_MM = (10.0, 3.0, 1.0)
"""Error levels whose first crossing is recorded (``first_episode_below_mm``), mm."""


def _record_update(loop: dict, out: dict, before: tuple[int, float, float]) -> None:
    """Keep the learner's own noise-free errors of the weights it was given (every update).

    BPTT's rollouts and node perturbation's noise-free baseline rollouts are noise-free reaches
    of the weights before the update, so they time the first crossing of each error level to
    one update, at no extra cost (``first_update_below_mm``; the evaluations every
    ``eval_every`` episodes time it to ``eval_every``).
    """
    err = out.get("noise_free_error_mm")
    if err is None:
        return
    episode, wall, train_time = before
    mean = float(err.mean())
    curve = loop.setdefault("update_curve", [])
    curve.append(
        [episode, mean, wall, train_time] + ([out["grad_norm"]] if "grad_norm" in out else [])
    )
    first = loop.setdefault("first_update_below_mm", {})
    for thr in THRESHOLDS_MM:
        key = f"{thr:g}"
        if key not in first and mean <= thr:
            first[key] = {"episode": episode, "wall_time_s": wall, "train_time_s": train_time}


def _evaluate_into(loop: dict, s: Setup, config: TrainingConfig, bar) -> None:
    ev = noise_free_evaluation(s)
    entry = {
        "episode": loop["episodes"],
        "train_time_s": loop["train_time_s"],
        "wall_time_s": loop["wall_time_s"],
        "mean_loss": ev["mean_loss"],
        "mean_error_mm": ev["mean_error_mm"],
        "loss": ev["loss"],
        "final_error_mm": ev["final_error_mm"],
        "x0_mean_norm": ev["x0_mean_norm"],
        **_norms(s.net),
        **({"mean_trajectory_loss": ev["mean_trajectory_loss"]} if "trajectory_loss" in ev else {}),
    }
    loop["eval_curve"].append(entry)
    for thr in THRESHOLDS_MM:
        key = f"{thr:g}"
        if key not in loop["first_below_mm"] and ev["mean_error_mm"] <= thr:
            loop["first_below_mm"][key] = loop["episodes"]
    if config.stop_at_error_mm is not None and ev["mean_error_mm"] <= config.stop_at_error_mm:
        loop["stopped_early"] = True
    bar.set_postfix_str(f"err {ev['mean_error_mm']:.2f} mm, loss {ev['mean_loss']:.2e}")


def _metrics(config: TrainingConfig, s: Setup, loop: dict) -> dict:
    last = loop["eval_curve"][-1]
    if last["episode"] != loop["episodes"]:
        raise RuntimeError("the last evaluation must be at the final episode")  # by construction
    ev = noise_free_evaluation(s)
    tt = loop["train_time_s"]
    return {
        "seed": config.seed,
        "method": config.method,
        "network": config.network,
        "episodes": loop["episodes"],
        "updates": loop["updates"],
        "wall_time_s": loop["wall_time_s"],
        "train_time_s": tt,
        "episodes_per_s": loop["episodes"] / tt if tt > 0 else None,
        "targets_m": s.targets.tolist(),
        "target_names": list(s.task.target_names),
        "final_error_mm": ev["final_error_mm"],
        "mean_error_mm": ev["mean_error_mm"],
        "std_error_mm": ev["std_error_mm"],
        "final_speed_mps": ev["final_speed_mps"],
        "final_loss": ev["loss"],
        **{k: ev[k] for k in ("trajectory_loss", "mean_trajectory_loss") if k in ev},
        **reach_evaluation(s),
        "loss_curve": [[e["episode"], e["mean_loss"]] for e in loop["eval_curve"]],
        "error_curve_mm": [[e["episode"], e["mean_error_mm"]] for e in loop["eval_curve"]],
        "eval_curve": loop["eval_curve"],
        "train_loss_curve": _thin(loop["train_curve"], 2000),
        "first_episode_below_mm": loop["first_below_mm"],
        "first_wall_time_below_mm": _first_wall_times(loop),
        "first_update_below_mm": loop.get("first_update_below_mm", {}),
        "update_curve": _thin(loop.get("update_curve", []), 4000),
        "stopped_early": loop["stopped_early"],
        "divergence_resets": loop.get("resets", []),
        **_floor(config, s),
        "norms": {**_norms(s.net), "x0_mean_norm": ev["x0_mean_norm"]},
        "memory": _memory(loop, s),
        "config": config.to_dict(),
        "machine": {
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
            "torch_threads": torch.get_num_threads(),
            "torch": torch.__version__,
        },
    }


def _rss_mib() -> float | None:
    """The process's resident memory now, MiB (None where /proc is missing)."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def _memory(loop: dict, s: Setup) -> dict:
    """Peak memory: the process's peak resident set (run alone in a process, the run's peak),
    its resident set when the loop started (after building the plant and networks), and the
    peak of the CUDA allocator on a GPU, MiB."""
    import resource

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # kB on Linux
    cuda = None
    if s.targets.device.type == "cuda":
        cuda = torch.cuda.max_memory_allocated(s.targets.device) / 2**20
    return {
        "peak_rss_mib": peak,
        "rss_at_start_mib": loop.get("rss_at_start_mib"),
        "cuda_peak_allocated_mib": cuda,
    }


def _first_wall_times(loop: dict) -> dict:
    """Wall time (s) of the evaluation that first found each error level (``first_below_mm``)."""
    at = {e["episode"]: e["wall_time_s"] for e in loop["eval_curve"]}
    return {k: at.get(ep) for k, ep in loop["first_below_mm"].items()}


def _floor(config: TrainingConfig, s: Setup) -> dict:
    """``exec_floor_mm`` (per target) and its mean, from the learned states (see the config)."""
    if config.floor_iterations == 0:
        return {"exec_floor_mm": None, "exec_floor_mean_mm": None}
    from .analysis.floor import LevenbergMarquardt, optimize_initial_states

    t0 = time.perf_counter()
    with torch.no_grad():
        x0 = s.net.final_state(s.task.input(s.targets))
    if s.task.trajectory is not None:  # the task's whole loss, trajectory terms included
        from .analysis.trajectory_floor import TrajectoryLM, trajectory_floor

        with s.arm.eager():
            res = trajectory_floor(
                s.reacher, s.targets, TrajectoryLM(config.floor_iterations), initial_states=x0
            )
        return {
            "exec_floor_mm": res["final_error_mm"],
            "exec_floor_mean_mm": res["mean_error_mm"],
            "exec_floor_wall_time_s": time.perf_counter() - t0,
            "exec_floor_loss": res["loss"],
            "exec_floor_reach_summary": res["summary"],
        }
    with s.arm.eager():  # a new batch size: compiling it would cost more than it saves
        res = optimize_initial_states(
            s.reacher,
            s.targets,
            LevenbergMarquardt(iterations=config.floor_iterations),
            initial_states=x0,
        )
    err = res.final_error_mm.double()
    return {
        "exec_floor_mm": err.tolist(),
        "exec_floor_mean_mm": float(err.mean()),
        "exec_floor_wall_time_s": time.perf_counter() - t0,
    }


def _thin(curve: list, n: int) -> list:
    if len(curve) <= n:
        return curve
    idx = np.unique(np.linspace(0, len(curve) - 1, n).round().astype(int))
    return [curve[i] for i in idx]
