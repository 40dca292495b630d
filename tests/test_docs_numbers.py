"""The numbers of the docs come from one source, and the verdicts follow the every-seed rule.

- The generated blocks of README.md, docs/index.md, docs/howto.md and
  docs/experiments/fault_tolerance.md are what ``scripts/results_page.py`` renders from
  ``docs/data/`` (a page edited by hand, or data changed without rerunning the script, fails).
- The verdict logic is checked on hand-made results: a claim met on every seed, one missed, one
  met here but missed on another machine, one measured on one seed only.
- Numbers quoted by hand on the pages owned here (Fig. 6 angles, Tables I and II, the untrained
  preparation state, the performance figures the README quotes) are checked against the code or
  against the page that measures them.
"""

from __future__ import annotations

import copy
import importlib.util
import json
import math
import re
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


rp = _load("results_page")


def test_generated_blocks_are_current():
    data = rp.load_data()
    pages = rp.render_pages(data, rp.load_others(summary=data))
    assert set(pages) == set(rp.PAGES)  # every page of PAGES has generated blocks
    stale = [rel for rel, text in pages.items() if (ROOT / rel).read_text() != text]
    assert not stale, f"run `python scripts/results_page.py` (stale: {stale})"


def _summary() -> dict:
    """A small hand-made reproduction summary (three seeds)."""
    return {
        "settings": {"seeds": [0, 1, 2], "learning": {"episodes": 1000}},
        "wall_time_s": 600.0,
        "results": {
            "learning": {
                "mean_error_mm_per_seed": [0.5, 0.9, 1.2],
                "wall_time_s": [100, 110, 120],
                "episodes": [1000, 1000, 1000],
            },
            "compare": {"two_faster_every_seed": True},
            "generalization": {
                "n_targets": 40,
                "iterations": 10,
                "long_iterations": 50,
                "idw_faster_every_seed": False,
                "short_mean_error_mm_per_seed": [0.5, 0.7, 0.8],  # one seed above 0.75
                "long_mean_error_mm_per_seed": [0.4, 0.6, 0.9],  # all below 1 here
                "short_mean_error_mm": 0.67,
                "short_std_error_mm": 0.2,
                "long_mean_error_mm": 0.63,
                "long_std_error_mm": 0.2,
                "basis_mean_error_mm": {"all": 0.5, "A,C,E,G": 0.6, "B,D,F,H": 0.7},
            },
            "fault_tolerance": {
                "trajectory": {
                    "training_seed": 0,
                    "spearman_rho": {"1.0": -0.95, "4.0": -0.85},
                    "grows_with_norm": True,
                }
            },
            "floor": {
                "table2-seed0": {"init": "table2", "mean_error_mm": 50.0},
                "default-seed0": {"init": "default", "mean_error_mm": 0.004},
            },
        },
    }


def _status(vs) -> dict:
    return {v.key: v.status for v in vs}


def test_verdicts_need_every_seed_and_every_machine():
    s = _summary()
    st = _status(rp.verdicts(s, []))
    assert st["fig4"] == "reproduced"  # 0.5, 0.9, 1.2 <= 1.60
    assert st["fig7"] == "reproduced" and st["fig10"] == "not"
    assert st["fig8"] == "not"  # 0.8 > 0.75 on one seed, although the mean 0.67 is below
    assert st["fig8-long"] == "reproduced"
    assert st["fig11-8"] == "not"  # measured on seed 0 only
    assert st["fig12-reaches"] == "deviation"
    assert st["execution-network"] == st["learning-rule"] == "deviation"
    # another machine's mean above the mark turns a yes into a no
    other = {"label": "machine B", "kind": "machine", "long_mean_error_mm": 1.43}
    other["long_std_error_mm"] = 3.0
    st = _status(rp.verdicts(s, [other]))
    assert st["fig8-long"] == "not"
    # a seed above the mark on another machine turns the Fig. 4 yes into a no
    other["learning_mean_error_mm_per_seed"] = [0.5, 1.7, 0.4]
    assert _status(rp.verdicts(s, [other]))["fig4"] == "not"
    # more seeds of the latent-space comparison: all three below 1 mm makes Fig. 11 a yes
    more = {
        "label": "more seeds",
        "kind": "seeds",
        "basis_mean_error_mm_by_training_seed": {
            "1": {"all": 0.8, "A,C,E,G": 0.9, "B,D,F,H": 0.95},
            "2": {"all": 0.7, "A,C,E,G": 1.2, "B,D,F,H": 0.5},
        },
    }
    st = _status(rp.verdicts(s, [more]))
    assert st["fig11-8"] == "reproduced" and st["fig11-4"] == "not"  # 1.2 mm for A, C, E, G


def test_verdict_texts_show_the_spread():
    s = _summary()
    other = {"label": "machine B", "kind": "machine"}
    other["learning_mean_error_mm_per_seed"] = [0.3, 1.1, 0.4]
    text = {v.key: v.text for v in rp.verdicts(s, [other])}
    assert "0.50-1.20 mm per seed, 0.30-1.10 on machine B" in text["fig4"]
    box = rp.verdict_block(s, [other], "docs")
    assert box.startswith('!!! abstract "What is reproduced"')
    assert box.index("**Reproduced**") < box.index("**Not reproduced**")
    readme = rp.verdict_block(s, [other], "readme")
    assert all(line.startswith(">") for line in readme.splitlines())
    assert "](docs/deviations.md)" in readme and "](deviations.md)" in box


def test_machines_table_and_values():
    s = _summary()
    s["results"]["bptt"] = {"BPTT": [{"mean_error_mm": m} for m in (191.2, 0.21, 107.7)]}
    other = {"label": "machine B", "kind": "machine", "wall_time_s": 2700.0}
    other["bptt_mean_error_mm_per_seed"] = [18.3, 0.79, 9.5]
    table = rp.machines_table(s, [dict(other, description="d")])
    assert "| BPTT, mm per seed | 191 / 0.21 / 108 | 18.3 / 0.79 / 9.50 |" in table
    assert "| total time | 10 min | 45 min |" in table
    v = rp.values(s, [other])
    assert v["reproduction-minutes"] == "10-45" and v["train-minutes"] == "2"


def test_data_files_hold_what_the_pages_need():
    data = rp.load_data()
    R = data["results"]
    assert len(R["learning"]["mean_error_mm_per_seed"]) == len(data["settings"]["seeds"])
    assert set(R["generalization"]["basis_mean_error_mm"]) == {"all", "A,C,E,G", "B,D,F,H"}
    for o in rp.load_others():
        assert o["kind"] in ("machine", "seeds") and o["label"] and o["description"]
    assert len(rp.load_others(summary=data)) == len(rp.load_others())  # all apply to the run
    quick = copy.deepcopy(data)
    quick["quick"], quick["settings"]["seeds"] = True, [0]
    assert rp.load_others(summary=quick) == []  # a quick run is not set beside full ones
    # a copy with one seed over the mark flips the Fig. 4 verdict: the box is data-driven
    flipped = copy.deepcopy(data)
    flipped["results"]["learning"]["mean_error_mm_per_seed"][0] = 2.0
    assert _status(rp.verdicts(flipped, rp.load_others()))["fig4"] == "not"


# ---------------------------------------------------------------------------- hand-quoted
def test_fig6_angles_quoted_as_the_code_draws_them():
    from neuromotor.experiments.untrained_targets import angles_deg

    a = angles_deg(20)
    assert a == pytest.approx([13.5 + 18 * k for k in range(20)])
    assert "13.5° + 18° k" in (ROOT / "docs" / "concepts.md").read_text()


def test_tables_one_and_two_match_the_code():
    from neuromotor.learning.node_perturbation import NodePerturbationConfig, NoiseFreeBaseline
    from neuromotor.networks import (
        EXECUTION_STEPS,
        PREPARATION_STEPS,
        ExecutionInit,
        ExecutionRNN,
        PreparationInit,
        PreparationRNN,
    )

    t1, d1 = PreparationInit.table1(), PreparationInit.default()
    assert (t1.p0, t1.B_p_bound, t1.b_p_bound, t1.J_p_std) == (0.3, 0.1, 0.6, 0.1)
    assert (d1.p0, d1.B_p_bound, d1.b_p_bound, d1.J_p_std) == (0.3, 0.1, 0.1, 0.1)
    t2, d2 = ExecutionInit.table2(), ExecutionInit.default()
    assert (t2.self_coupling, t2.spectral_radius, t2.rest_excitation) == (0.0, 0.95, None)
    assert (d2.self_coupling, d2.spectral_radius, d2.rest_excitation) == (0.8, 0.99, 0.2)
    assert (d2.p0, d2.J_e_std, d2.V_e_bound) == (0.3, 0.1, 0.2)
    rule = NodePerturbationConfig.default()
    assert rule.sigma == 0.1 and rule.antithetic and isinstance(rule.baseline, NoiseFreeBaseline)
    assert (PREPARATION_STEPS, EXECUTION_STEPS) == (101, 270)
    for net in (PreparationRNN(generator=0), ExecutionRNN(generator=0)):
        assert (net.n_neurons, net.tau_s, net.dt_s) == (200, 0.01, 0.001)
    text = (ROOT / "docs" / "concepts.md").read_text()
    for row in ("| b^P | initial bias | U(-0.6, 0.6) | **U(-0.1, 0.1)** (`b_p_bound`) |",
                "| t_2 | execution period | 0.27 s | 0.27 s (270 steps) |"):  # fmt: skip
        assert row in text


def test_untrained_preparation_state_norms():
    """concepts.md: ``‖x_p(t1)‖`` of 8.9-10.6 (Table I's bias) and 3.2-6.8 (the default)."""
    from neuromotor.networks import PreparationInit, PreparationRNN
    from neuromotor.plant.kinematics import HandKinematics
    from neuromotor.task import CenterOutTask

    task = CenterOutTask().bind(HandKinematics())
    u = task.input(task.targets())
    text = (ROOT / "docs" / "concepts.md").read_text()
    cases = ((PreparationInit.table1(), (8.9, 10.6)), (PreparationInit.default(), (3.2, 6.8)))
    for init, quoted in cases:
        norms = torch.cat(
            [PreparationRNN(init, generator=g).final_state(u).norm(dim=-1) for g in (0, 1, 2)]
        ).detach()
        assert float(norms.min()) == pytest.approx(quoted[0], abs=0.05)
        assert float(norms.max()) == pytest.approx(quoted[1], abs=0.05)
        assert f"{quoted[0]}-{quoted[1]}" in text


def test_readme_performance_figures_are_the_measured_ones():
    """README quotes 67x (rigid vs OpenSim's compliant model), 26x like for like, ~8 ms."""
    readme = (ROOT / "README.md").read_text()
    perf = (ROOT / "docs" / "performance.md").read_text()
    cpp_row = r"\| C\+\+ \| 1 \| [\d ]+ \| [\d ]+ \| [\d.]+ \| [\d.]+ \| 7\.6 \| 67 \|"
    assert "67x" in readme and re.search(cpp_row, perf)
    assert "26x" in readme and "26 (compiled)" in perf
    assert "about 8 ms" in readme


def test_no_internal_language_on_these_pages():
    pages = ["README.md", "docs/index.md", "docs/concepts.md", "docs/installation.md"]
    pages += ["docs/notation.md", "docs/howto.md", "docs/experiments/fault_tolerance.md"]
    for rel in pages:
        text = (ROOT / rel).read_text()
        hits = re.findall(r"[^.\n]*\bissues?\b[^.\n]*", text, re.I)
        assert not hits, f"{rel}: {hits}"


def test_floor_figure_data():
    """concepts.md's floor figure: with Table II five of the eight targets stay more than 10 mm
    away; the default reaches every target to within 0.01 mm."""
    path = ROOT / "docs" / "data" / "floor_seed0.json"
    d = json.loads(path.read_text())
    t2, df = d["table2"]["final_error_mm"], d["default"]["final_error_mm"]
    assert len(t2) == len(df) == 8
    assert sum(e > 10 for e in t2) == 5 and d["table2"]["mean_error_mm"] > 10
    assert max(df) < 0.01
    assert math.isclose(d["default"]["mean_error_mm"], sum(df) / 8, rel_tol=1e-6)
    assert (ROOT / "docs" / "figures" / "floor_table2_vs_default.png").stat().st_size > 10_000
