"""The figure of a sweep: final error against each varied key (``neuromotor sweep``)."""

from __future__ import annotations

import json
import math
from pathlib import Path

from . import plt, save

__all__ = ["plot_sweep"]


def _number(text: str) -> float | None:
    try:
        v = json.loads(text)
    except (json.JSONDecodeError, TypeError):
        return None
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        return None
    return float(v)


def plot_sweep(rows: list[dict], keys: list[str], path: str | Path) -> None:
    """One panel per varied key: each finished run's final error (dots) and the mean (line).

    Args:
        rows: the rows of ``sweep.csv`` (``status``, ``final_error_mm`` and one entry per key,
            the value as text).
        keys: the varied keys (``seed`` last).
        path: PNG to write.

    A key whose values are all numbers gets a numeric axis (logarithmic when they are positive
    and span a factor of 10 or more); other values are placed in the order of the sweep. The
    error axis is logarithmic, with the 1 mm mark dashed.
    """
    done = [r for r in rows if r["status"] == "done" and r["final_error_mm"] is not None]
    fig, axes = plt.subplots(1, len(keys), figsize=(3.6 * len(keys), 3.2), squeeze=False)
    for ax, key in zip(axes[0], keys, strict=True):
        order = list(dict.fromkeys(r[key] for r in rows))
        nums = [_number(v) for v in order]
        numeric = all(n is not None for n in nums)
        pos = (
            dict(zip(order, nums, strict=True)) if numeric else {v: i for i, v in enumerate(order)}
        )
        xs = [pos[r[key]] for r in done]
        ax.scatter(xs, [r["final_error_mm"] for r in done], s=14, alpha=0.6, color="tab:blue")
        means = []
        for v in order:
            e = [r["final_error_mm"] for r in done if r[key] == v]
            if e:
                means.append((pos[v], sum(e) / len(e)))
        if len(means) > 1 and key != "seed":
            mx, my = zip(*sorted(means), strict=True)
            ax.plot(mx, my, "-o", color="tab:orange", ms=4, label="mean")
            ax.legend(fontsize=7)
        if numeric and min(nums) > 0 and max(nums) >= 10 * min(nums):
            ax.set_xscale("log")
        elif numeric and all(n == int(n) for n in nums):
            from matplotlib.ticker import MaxNLocator

            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        if not numeric:
            ax.set_xticks(range(len(order)), order, rotation=30, ha="right", fontsize=7)
        if done and min(r["final_error_mm"] for r in done) > 0:
            ax.set_yscale("log")
        ax.axhline(1.0, color="0.5", ls="--", lw=0.8)
        ax.set_xlabel(key)
        ax.set_ylabel("final error (mm)")
        ax.grid(alpha=0.3)
    failed = sum(r["status"] != "done" for r in rows)
    title = f"{len(done)} finished runs" + (f" ({failed} failed or unfinished: not shown)"
                                            if failed else "")  # fmt: skip
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    save(fig, str(path))
