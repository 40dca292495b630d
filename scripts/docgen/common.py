"""What every page of the docs' generated blocks shares: the data files and the formatting."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))  # this checkout's neuromotor (eq. (32)'s weights, measures)
DATA = ROOT / "docs" / "data" / "reproduction.json"
OTHERS = ROOT / "docs" / "data" / "other_runs.json"

FIG8_MM, LONG_MM, FIG4_MM, RHO_MARK = 0.75, 1.0, 1.60, -0.8
DEFAULT_GOAL_MM, DEFAULT_SEED_MM = 0.6, 0.8  # the project's goal for the default search
BPTT_GOAL_MM = 1.0  # the project's goal for BPTT's final error, every seed
BASES = (("all", "8 learned states"), ("A,C,E,G", "A, C, E, G"), ("B,D,F,H", "B, D, F, H"))


# ---------------------------------------------------------------------------- reading a run
def load_run(run_dir: Path) -> dict:
    """A run's ``summary.json``, with what the pages need from the run's folders added.

    Added to ``results["generalization"]``: per target set, the mean final speed of the plane's
    optimum per seed (``plane_{set}["optimum_mean_final_speed_mps"]``, from each seed's
    ``generalization/seed{s}/study.json``) and eq. (32)'s weights (``eq32_gamma``), from which
    the pages price that speed in mm of position error.
    """
    summary = json.loads((run_dir / "summary.json").read_text())
    g = summary["results"].get("generalization")
    if g is not None:
        for name, speeds in _plane_speeds(run_dir, g).items():
            g[f"plane_{name}"]["optimum_mean_final_speed_mps"] = speeds
        g.setdefault("eq32_gamma", _eq32_gamma())
    return summary


def _plane_speeds(run_dir: Path, g: dict) -> dict[str, list[float]]:
    """Per target set, per seed: the mean final speed of the plane's optimum, m/s.

    The optimum of a target is the rho-2 search with the lowest loss (``plane_optimum``'s
    ``source`` indexes library + CMA-ES, the gradient search, and on the tuned set Fig. 11's
    library search of the 8 states, the order of ``experiments.generalization``).
    """
    out: dict[str, list[float]] = {}
    for name in ("tuned", "heldout"):
        keys = [f"library_cmaes/{name}", f"gradient_rho2/{name}"]
        keys += ["fig11_library/all"] if name == "tuned" else []
        speeds = []
        for s in g["seeds"]:
            path = run_dir / "generalization" / f"seed{s}" / "study.json"
            if not path.exists():
                return {}
            study = json.loads(path.read_text())
            src = study["plane_optimum"][name]["source"]
            v = [study["searches"][keys[k]]["final_speed_mps"][i] for i, k in enumerate(src)]
            speeds.append(float(np.mean(v)))
        out[name] = speeds
    return out


def _eq32_gamma() -> dict[str, float]:
    """Eq. (32)'s weights of the default task, as the code has them."""
    import dataclasses

    from neuromotor.task import CenterOutTask

    f = {x.name: x.default for x in dataclasses.fields(CenterOutTask)}
    return {"gamma1": float(f["gamma1"]), "gamma2_s2": float(f["gamma2_s2"])}


def load_data(path: Path = DATA) -> dict:
    return json.loads(path.read_text())


def load_others(path: Path = OTHERS, summary: dict | None = None) -> list[dict]:
    """The runs of ``other_runs.json`` that apply to ``summary``'s settings (all if None)."""
    runs = json.loads(path.read_text())["runs"] if path.exists() else []
    if summary is None:
        return runs
    s = summary["settings"]
    key = {
        "seeds": list(s["seeds"]),
        "episodes": s["learning"]["episodes"],
        "quick": bool(summary.get("quick")),
    }
    return [r for r in runs if r.get("applies_to", key) == key]


# ---------------------------------------------------------------------------- formatting
def _mm(v: float) -> str:
    """A distance in mm with 2 significant figures below 10, else 3 (``0.46``, ``3.5``, ``191``)."""
    if v >= 100:
        return f"{v:.0f}"
    if v >= 10:
        return f"{v:.1f}"
    return f"{v:.2f}"


def _span(values) -> str:
    lo, hi = min(values), max(values)
    return _mm(lo) if _mm(lo) == _mm(hi) else f"{_mm(lo)}-{_mm(hi)}"


def _rho_span(values) -> str:
    lo, hi = min(values), max(values)
    return f"{hi:.2f}" if f"{lo:.2f}" == f"{hi:.2f}" else f"{hi:.2f} to {lo:.2f}"


def _norms(d: dict) -> dict[float, float]:
    """A dict keyed by noise norm ("1", "1.0" or 1.0) keyed by float."""
    return {float(k): v for k, v in d.items()}


def _minutes(seconds: float) -> str:
    return f"{seconds / 60:.0f}"


def _code(o: dict) -> str:
    """The code another run names, as " (commit ...)", or ""."""
    return f" ({o['code']})" if o.get("code") else ""


def _every(values, ok) -> bool:
    return all(ok(v) for v in values)


def _seeds_note(n: int, seeds: list[int]) -> str:
    """The words "per seed" when ``n`` seeds cover the run's, else "seed 0 only"."""
    return "per seed" if n >= len(seeds) else f"seed {seeds[0]} only"


def _by_seed(d: dict) -> list[dict]:
    """The values of a dict keyed by seed ("0" or 0), in seed order."""
    return [d[k] for k in sorted(d, key=int)]


def _floor_span(values) -> str:
    lo, hi = min(values), max(values)
    return f"{lo:.4f}" if f"{lo:.4f}" == f"{hi:.4f}" else f"{lo:.4f}-{hi:.4f}"


def _per_seed(v) -> str:
    return " / ".join(_mm(x) for x in v)


def _mean_pm(m, s) -> str:
    return f"{_mm(m)} ± {_mm(s)} mm"


# ---------------------------------------------------------------------------- generalization
def _f(x: float) -> str:
    return f"{x:.2f}"


def _table(head: list[str], rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    return "\n".join(out + ["| " + " | ".join(r) + " |" for r in rows])
