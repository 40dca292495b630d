"""A trained run shipped with the package, so that generalization works without training first.

``run_dir()`` is a training run directory (``checkpoint.pt`` with the learned preparation weights
and the run's configuration, and its ``metrics.json``) usable wherever a ``--checkpoint DIR`` is:
``training.load_trained``, ``generalization.generalize``, ``analysis.fault_tolerance`` and the
``neuromotor evaluate / generalize / fault-tolerance`` commands. The execution network is not
stored: it is rebuilt from the run's seed, exactly as ``neuromotor train`` built it.

The shipped run is ``neuromotor train`` with the default settings and seed 0 (see its
``metrics.json`` for the episodes, the wall time and the final errors). It is slimmed with
``slim_checkpoint`` (weights, configuration and counters; no optimizer or generator state), so it
can be evaluated and searched from but not resumed.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

import torch

__all__ = ["run_dir", "slim_checkpoint", "RUN_NAME"]

RUN_NAME = "np-two-rnn-seed0"


def run_dir() -> Path:
    """The directory of the shipped run (inside the installed package)."""
    return Path(str(files(__package__) / RUN_NAME))


def slim_checkpoint(src_dir: str | Path, dst_dir: str | Path) -> Path:
    """Copy a finished run's weights, configuration and metrics without the learner state.

    Args:
        src_dir: a finished training run (``checkpoint.pt`` and ``metrics.json``).
        dst_dir: where the slim copy goes (created).

    Returns:
        the slim checkpoint's path.
    """
    from ..training import CHECKPOINT, METRICS, load_checkpoint

    _, ckpt = load_checkpoint(src_dir)
    loop = {k: v for k, v in ckpt["loop"].items() if k in ("episodes", "updates", "wall_time_s")}
    slim = {**ckpt, "learner": None, "loop": loop}
    dst = Path(dst_dir)
    dst.mkdir(parents=True, exist_ok=True)
    torch.save(slim, dst / CHECKPOINT)
    (dst / METRICS).write_text((Path(src_dir) / METRICS).read_text())
    return dst / CHECKPOINT
