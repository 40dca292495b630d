"""Short BPTT training runs for tuning ``BPTTConfig`` (the table in docs/learning.md).

    python scripts/bptt_tuning.py OUT_DIR NAME SEEDS EPISODES [KEY=VALUE ...]

trains ``TrainingConfig.make("bptt")`` with the ``KEY=VALUE`` overrides (the ``--set`` syntax of
``neuromotor train``) for each seed in SEEDS (comma-separated) into ``OUT_DIR/NAME-seedS``, one
after the other on one torch thread, skipping runs that finished, and prints one line per run:
final and best noise-free mean error, the first update at or below 1 mm, the divergence resets
and the wall time. Tuning uses seeds 0-2 only.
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
    main(*sys.argv[1:])
