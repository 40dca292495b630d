"""The numbers of the docs come from one source, and the verdicts are classified fairly.

- The generated blocks of the pages of ``PAGES`` (README.md, docs/index.md, the how-to, the
  experiment pages, the execution-network, deviations, learning and human-like pages) and
  docs/results.md are what ``scripts/results_page.py`` renders from ``docs/data/`` (a page
  edited by hand, or data changed without rerunning the script, fails); an inline marker never
  starts a line.
- The verdict logic is checked on hand-made results: a claim met on every seed, one met on some
  seeds, one measured on one seed only, one missed on every seed, a trend the paper gives no
  number for; runs of older code or on other machines change no verdict; the project's goals
  beyond the paper (default search, BPTT, human-like reaches, Fig. 12's rho) met and missed.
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
    pages["docs/results.md"] = rp.results_markdown(data, rp.load_others(summary=data))
    stale = [rel for rel, text in pages.items() if (ROOT / rel).read_text() != text]
    assert not stale, f"run `python scripts/results_page.py` (stale: {stale})"


def _search(per_seed, heldout=None) -> dict:
    """A search's result as ``experiments.generalization`` writes it (mm per seed)."""
    heldout = per_seed if heldout is None else heldout

    def one(v):
        return {"per_seed_mm": v, "mean_error_mm": sum(v) / len(v), "std_error_mm": 0.1,
                "rollouts_per_target": [100.0] * len(v)}  # fmt: skip

    return {"tuned": one(per_seed), "heldout": one(heldout)}


def _human(linearity, r2, peaks, error, speed) -> dict:
    return {"mean_linearity": linearity, "mean_speed_profile_r2": r2, "single_peak": peaks,
            "mean_error_mm": error, "mean_final_speed_mps": speed}  # fmt: skip


GOALS = {"mean_linearity": 0.10, "mean_speed_profile_r2": 0.90, "single_peak": 8,
         "mean_error_mm": 1.0, "mean_final_speed_mps": 0.02, "new_linearity": 0.15,
         "new_r2": 0.85, "new_error_mm": 1.0}  # fmt: skip


def _summary() -> dict:
    """A small hand-made reproduction summary (three seeds)."""
    G = {
        "n_targets": 40,
        "iterations": 10,
        "long_iterations": 50,
        "seeds": [0, 1, 2],
        "target_sample_seed": 2022,
        "heldout_target_seed": 7,
        "idw_faster": False,
        "defaults": {"init": "library", "method": "gradient", "latent_dim": 4, "iterations": 10},
        "fig11_library": {
            "all": [0.5, 0.6, 0.9],
            "A,C,E,G": [0.6, 1.2, 0.7],
            "B,D,F,H": [0.4, 0.5, 0.6],
        },  # fmt: skip
        "fig11_paper": {"all": 0.5, "A,C,E,G": 0.6, "B,D,F,H": 0.7},  # seed 0 only
    }
    searches = {
        "paper": _search([0.5, 0.7, 0.8]),  # one seed above 0.75, although the mean is below
        "paper_bounded": _search([0.5, 0.6, 0.7]),  # every seed below 0.75
        "default": _search([0.5, 0.55, 0.7], [0.4, 0.5, 0.6]),  # mean <= 0.6, seeds <= 0.8
    }
    for key, d in searches.items():
        G[f"{key}_tuned"], G[f"{key}_heldout"] = d["tuned"], d["heldout"]
    human = _human(0.05, 0.95, 8, 0.8, 0.01)
    return {
        "settings": {"seeds": [0, 1, 2], "learning": {"episodes": 1000}},
        "wall_time_s": 600.0,
        "machine": "x86_64, Linux, 2 CPUs",
        "results": {
            "learning": {
                "mean_error_mm_per_seed": [0.5, 0.9, 1.2],
                "wall_time_s": [100, 110, 120],
                "episodes": [1000, 1000, 1000],
            },
            "compare": {"two_faster_every_seed": True},
            "generalization": G,
            "fault_tolerance": {
                "trajectory": {
                    "training_seed": 0,
                    "spearman_rho": {"1.0": -0.95, "4.0": -0.85},
                    "grows_with_norm": True,
                }
            },
            "floor": {
                "table2-seed0": {"init": "table2", "seed": 0, "mean_error_mm": 50.0},
                "default-seed0": {"init": "default", "seed": 0, "mean_error_mm": 0.004},
            },
            "bptt": {
                "runs": {
                    "BPTT": [{"final_error_mm": e, "episodes": 8000} for e in (0.5, 0.8, 0.9)],
                    "node perturbation": [{"final_error_mm": e} for e in (0.5, 0.9, 1.2)],
                },
                "ratio": {"first_1mm_episode": 0.04},
            },
            "human_like": {
                "goals": GOALS,
                "human": {str(s): dict(human) for s in (0, 1, 2)},
                "human_new_targets": {str(s): _human(0.1, 0.9, 8, 0.9, 0.01) for s in (0, 1, 2)},
            },
        },
    }


def _status(vs) -> dict:
    return {v.key: v.status for v in vs}


MORE_SEEDS = {  # fault tolerance on seeds 1 and 2, measured by older code
    "label": "more seeds",
    "kind": "seeds",
    "code": "commit abc",
    "spearman_rho_by_training_seed": {
        "1": {"trajectory": {"1.0": -0.9, "4.0": -0.82}},
        "2": {"trajectory": {"1.0": -0.99, "4.0": -0.9}},
    },
}


def test_verdicts_are_classified_on_this_runs_seeds():
    s = _summary()
    st = _status(rp.verdicts(s, []))
    assert st["fig4"] == "reproduced"  # 0.5, 0.9, 1.2 <= 1.60
    assert st["fig7"] == "reproduced" and st["fig10"] == "not"  # idw never faster
    assert st["fig8"] == "partly"  # 0.8 > 0.75 on one seed, although the mean 0.67 is below
    assert st["fig8-box"] == "deviation"  # in the box every seed is below 0.75
    assert st["fig8-default"] == "deviation"  # library start, gradient search, both target sets
    assert st["fig11-8-paper"] == st["fig11-4-paper"] == "partly"  # measured on seed 0 only
    assert st["fig11-8-library"] == "deviation"  # 0.5, 0.6, 0.9 < 1
    assert st["fig11-4-library"] == "partly"  # 1.2 mm for A, C, E, G on seed 1: 2 of 3 seeds
    assert st["fig12-reaches"] == "trend"  # the paper gives no number: the sign is the claim
    assert st["fig5-9"] == "trend"
    assert st["goal-spearman"] == "unmet"  # rho <= -0.8 on seed 0 only: too few seeds
    assert st["default-search"] == st["bptt"] == st["human-like"] == "met"
    assert st["human-like-new"] == "met"
    assert set(st.values()) <= set(rp.PAPER_STATUSES) | {"met", "unmet"}
    # runs of older code and of other machines decide nothing
    other = {"label": "machine B", "kind": "machine", "paper_bounded_mean_error_mm": 1.43}
    other["learning_mean_error_mm_per_seed"] = [0.5, 1.7, 0.4]
    assert _status(rp.verdicts(s, [MORE_SEEDS, other])) == st
    # every seed of this run analysed by today's code: the project's mark can be met
    F = s["results"]["fault_tolerance"]["trajectory"]
    F["spearman_rho_by_training_seed"] = {"1": {"1.0": -0.9, "4.0": -0.82}, "2": {"4.0": -0.9}}
    assert _status(rp.verdicts(s, []))["goal-spearman"] == "met"
    F["spearman_rho"] = {"1.0": 0.1, "4.0": -0.85}  # a positive rho: the trend is missed
    assert _status(rp.verdicts(s, []))["fig12-reaches"] == "not"
    # every seed above the mark: not reproduced, with the measured reason linked
    s["results"]["learning"]["mean_error_mm_per_seed"] = [1.7, 1.8, 2.0]
    s["results"]["generalization"]["paper_tuned"]["per_seed_mm"] = [2.1, 2.5, 2.2]
    vs = {v.key: v for v in rp.verdicts(s, [])}
    assert vs["fig4"].status == vs["fig8"].status == "not"
    assert "#choosing-the-defaults" in vs["fig8"].text
    # a paper-literal Fig. 11 measured on every seed, all below 1 mm, is a yes
    s["results"]["generalization"]["fig11_paper"] = {b: [0.5, 0.6, 0.7] for b in
                                                     ("all", "A,C,E,G", "B,D,F,H")}  # fmt: skip
    st = _status(rp.verdicts(s, []))
    assert st["fig11-8-paper"] == st["fig11-4-paper"] == "reproduced"


def test_classify():
    assert rp.classify([True, True, True], 3) == "reproduced"
    assert rp.classify([True, True, True], 3, deviation=True) == "deviation"
    assert rp.classify([True, False, True], 3) == "partly"
    assert rp.classify([True], 3) == rp.classify([False], 3) == "partly"  # too few seeds
    assert rp.classify([False, False, False], 3) == "not"


def test_goals_beyond_the_paper_fail_on_one_seed_or_too_few():
    s = _summary()
    G, R = s["results"]["generalization"], s["results"]
    G["default_tuned"]["per_seed_mm"] = [0.3, 0.4, 0.85]  # mean 0.52, one seed above 0.8
    R["bptt"]["runs"]["BPTT"][2]["final_error_mm"] = 1.2
    R["human_like"]["human_new_targets"]["1"]["mean_speed_profile_r2"] = 0.5
    del R["human_like"]["human"]["1"], R["human_like"]["human"]["2"]  # seed 0 only
    st = _status(rp.verdicts(s, []))
    assert st["default-search"] == st["bptt"] == "unmet"
    assert st["human-like"] == st["human-like-new"] == "unmet"
    text = {v.key: v.text for v in rp.verdicts(s, [])}
    assert "(seed 0 only)" in text["human-like"]
    s = _summary()
    s["results"]["generalization"]["default_heldout"]["per_seed_mm"] = [0.7, 0.7, 0.7]
    assert _status(rp.verdicts(s, []))["default-search"] == "unmet"  # held-out mean 0.7


def test_verdict_texts_and_the_box():
    s = _summary()
    other = {"label": "machine B", "kind": "machine", "code": "commit abc"}
    other["learning_mean_error_mm_per_seed"] = [0.3, 1.1, 0.4]
    text = {v.key: v.text for v in rp.verdicts(s, [other])}
    assert "0.50-1.20 mm per seed;" in text["fig4"] and "machine B" not in text["fig4"]
    assert "met on 2 of 3" in text["fig11-4-library"]
    box = rp.verdict_block(s, [other, MORE_SEEDS], "docs")
    assert box.startswith('!!! abstract "What is reproduced"')
    order = ["rests on two documented deviations", "**Reproduced**",
             "**Reproduced with a documented deviation**", "**Trend reproduced",
             "**Partly, or too few seeds**", "**Not reproduced**", "**The project's own goals",
             "**Robustness notes**"]  # fmt: skip
    pos = [box.index(x) for x in order]
    assert pos == sorted(pos)
    assert "**met**: The default search" in box
    assert "Machine B (commit abc): Fig. 4 0.30-1.10 mm per seed" in box
    assert "More seeds (commit abc): Fig. 12 along the reaches, seeds 1, 2" in box
    readme = rp.verdict_block(s, [other], "readme")
    assert all(line.startswith(">") for line in readme.splitlines())
    assert "](docs/deviations.md)" in readme and "](deviations.md)" in box
    short = rp.verdict_summary(s, [other], "readme").splitlines()
    assert len(short) == 6 and short[0].startswith("- **Reproduced**: Fig. 4")
    assert short[-1] == "- **The project's own goals** beyond the paper: 4 of 5 met."


def test_inline_markers_never_start_a_line(tmp_path, monkeypatch):
    page = tmp_path / "page.md"
    page.write_text(
        "took\n<!-- generated:reproduction-minutes -->1<!-- /generated:reproduction-minutes -->\n"
    )
    monkeypatch.setattr(rp.render, "ROOT", tmp_path)
    monkeypatch.setattr(rp.render, "PAGES", {"page.md": "docs"})
    with pytest.raises(SystemExit, match="starts a line"):
        rp.render_pages(_summary(), [])
    page.write_text(
        "took <!-- generated:reproduction-minutes -->1<!-- /generated:reproduction-minutes -->\n"
    )
    assert (
        "took <!-- generated:reproduction-minutes -->10<"
        in rp.render_pages(_summary(), [])["page.md"]
    )


def test_machines_table_and_values():
    s = _summary()
    s["results"]["bptt"]["runs"]["BPTT"] = [{"final_error_mm": m} for m in (191.2, 0.21, 107.7)]
    other = {"label": "machine B", "kind": "machine", "description": "d"}
    other["paper_bounded_mean_error_mm"], other["paper_bounded_std_error_mm"] = 3.54, 4.49
    table = rp.machines_table(s, [other])
    assert "| BPTT, mm per seed | 191 / 0.21 / 108 | - |" in table  # not measured there
    assert "| the same in the box | 0.60 ± 0.10 mm | 3.54 ± 4.49 mm |" in table
    assert "| total time | 10 min | - |" in table
    v = rp.values(s, [other])
    assert v["reproduction-minutes"] == "10" and v["train-minutes"] == "2"


def test_plane_price_and_speeds(tmp_path):
    """The plane's optimum: its speed per target from the search that found it, priced by
    sqrt(gamma2 / gamma1): 14.1 mm/s at gamma2 = 0.005 s^2 costs like 1 mm."""
    study = {
        "plane_optimum": {"tuned": {"source": [0, 1, 2]}, "heldout": {"source": [1, 0, 0]}},
        "searches": {
            "library_cmaes/tuned": {"final_speed_mps": [0.01, 0.5, 0.5]},
            "gradient_rho2/tuned": {"final_speed_mps": [0.5, 0.02, 0.5]},
            "fig11_library/all": {"final_speed_mps": [0.5, 0.5, 0.03]},
            "library_cmaes/heldout": {"final_speed_mps": [0.5, 0.04, 0.04]},
            "gradient_rho2/heldout": {"final_speed_mps": [0.01, 0.5, 0.5]},
        },
    }
    (tmp_path / "generalization" / "seed3").mkdir(parents=True)
    (tmp_path / "generalization" / "seed3" / "study.json").write_text(json.dumps(study))
    speeds = rp._plane_speeds(tmp_path, {"seeds": [3]})
    assert speeds["tuned"] == pytest.approx([0.02]) and speeds["heldout"] == pytest.approx([0.03])
    G = {"plane_tuned": {"optimum_per_seed_mm": [0.5], "optimum_mean_final_speed_mps": [0.0141421]},
         "eq32_gamma": {"gamma1": 1.0, "gamma2_s2": 0.005}}  # fmt: skip
    assert rp._plane(G)["price"] == pytest.approx([1.0], rel=1e-5)
    assert rp._eq32_gamma() == {"gamma1": 1.0, "gamma2_s2": 0.005}  # the task's defaults


def test_rows_measured_on_fewer_seeds_say_so():
    seeds = [0, 1, 2]
    assert rp.only_note("training seed 0", seeds) == "training seed 0 only"
    assert rp.only_note("seeds 0, 1; 5 min", seeds) == "seeds 0, 1 only; 5 min"
    assert rp.only_note("seed 0, 30 iterations", seeds) == "seed 0 only, 30 iterations"
    assert rp.only_note("training seed 0 only; whole plane", seeds).count("only") == 1
    for full in ("training and search seeds 0, 1, 2", "seeds 0, 1, 2; 8000 episodes"):
        assert rp.only_note(full, seeds) == full
    assert rp.only_note("seed 0", [0]) == "seed 0"  # a one-seed run


def test_data_files_hold_what_the_pages_need():
    data = rp.load_data()
    R, seeds = data["results"], data["settings"]["seeds"]
    assert len(R["learning"]["mean_error_mm_per_seed"]) == len(seeds)
    G = R["generalization"]
    assert set(G["fig11_library"]) == {"all", "A,C,E,G", "B,D,F,H"}
    assert len(G["plane_tuned"]["optimum_mean_final_speed_mps"]) == len(seeds)  # from load_run
    assert set(G["eq32_gamma"]) == {"gamma1", "gamma2_s2"}
    assert len(R["bptt"]["runs"]["BPTT"]) == len(seeds)
    assert set(data["figure_captions"]) == set(data["figures"])
    for name in data["figures"]:
        assert (ROOT / "docs" / "figures" / "results" / name).exists()
    others = rp.load_others()
    for o in others:
        assert o["kind"] in ("machine", "seeds") and o["label"] and o["description"] and o["code"]
        like = copy.deepcopy(data)  # a run of the settings the entry applies to
        a = o["applies_to"]
        like["quick"], like["settings"]["seeds"] = a["quick"], a["seeds"]
        like["settings"]["learning"]["episodes"] = a["episodes"]
        assert o in rp.load_others(summary=like)
    quick = copy.deepcopy(data)
    quick["quick"], quick["settings"]["seeds"] = True, [0]
    assert rp.load_others(summary=quick) == []  # a quick run is not set beside full ones
    # a copy with one seed over the mark flips the Fig. 4 verdict: the box is data-driven
    flipped = copy.deepcopy(data)
    flipped["results"]["learning"]["mean_error_mm_per_seed"][0] = 2.0
    assert _status(rp.verdicts(flipped, others))["fig4"] == "partly"


def test_generalization_and_human_like_blocks_follow_the_data():
    data = rp.load_data()
    G = data["results"]["generalization"]
    table = rp.rho_table(data)
    for j, r in enumerate(G["rho"]["rho"]):
        mean = sum(row[j] for row in G["rho"]["gradient"]) / len(G["rho"]["gradient"])
        line = next(x for x in table.splitlines() if x.startswith(f"| {r} |"))
        assert f"| {mean:.2f} |" in line
    res = rp.generalization_results(data)
    assert f"| {G['default_tuned']['mean_error_mm']:.2f} ± " in res
    for g in G["growth"].values():  # the zero-shot table has a row per stage
        assert all(f"| {stage} ({n} entries) |" in res
                   for stage, n in zip(g["stages"], g["library_size"], strict=True))  # fmt: skip
    text = (ROOT / "docs" / "experiments" / "generalization.md").read_text()
    assert "PLANE_" not in text and "RHO_TABLE" not in text and "RESULTS_PLACEHOLDER" not in text
    H = data["results"]["human_like"]
    floor = rp.human_floor(data)
    for fl in H["floor"].values():
        assert f"| {fl['summary']['mean_final_error_mm']:.2f} |" in floor
    assert "\nFLOOR\n" not in (ROOT / "docs" / "human_like.md").read_text()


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


# words about how the project was made, not about the library
_INTERNAL = r"goals of section|\bthe lead\b|plant issue|development runs?\b|developed on"


def test_no_placeholders_or_internal_wording_on_the_site():
    pages = ["README.md"] + sorted(str(p.relative_to(ROOT)) for p in (ROOT / "docs").rglob("*.md"))
    for rel in pages:
        text = (ROOT / rel).read_text()
        assert not re.findall(r"^(RESULTS|PRESET|FLOOR)$", text, re.M), rel
        hits = re.findall(rf"[^.\n]*(?:{_INTERNAL})[^.\n]*", text, re.I)
        assert not hits, f"{rel}: {hits}"
        assert "+-" not in text.replace("`", ""), f"{rel}: '+-' where the site writes '±'"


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
