"""``neuromotor reproduce``: settings, target sets, the summary table, reruns (a tiny run)."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest

from neuromotor import reproduce as rp
from neuromotor.cli import main

TINY = dataclasses.replace(
    rp.ReproduceSettings.quick(),
    episodes=520,  # one update of the default rule (8 x 64 + 8 episodes)
    eval_every=520,
    compare_episodes=520,
    bptt_episodes=16,
    untrained_targets=4,
    new_targets=3,
    iterations=2,
    long_iterations=3,
    popsize=4,
    targets_per_circle=2,
    circle_radii_m=(0.1, 0.06),
    fault_norms=(1.0, 4.0),
    fault_targets=1,
    floor_iterations=1,
)


@pytest.mark.parametrize(
    "change, match",
    [
        ({"seeds": ()}, "seeds"),
        ({"seeds": (0, 0)}, "seeds"),
        ({"seeds": (-1,)}, "seed"),
        ({"episodes": 0}, "episodes"),
        ({"popsize": 1}, "popsize"),
        ({"circle_radii_m": (0.15,)}, "radii"),
        ({"fault_norms": (0.0,)}, "fault_norms"),
        ({"stop_at_error_mm": -1.0}, "stop_at_error_mm"),
        ({"floor_iterations": 0}, "floor_iterations"),
        ({"fault_targets": 3}, "fault_targets"),
    ],
)
def test_bad_settings_raise(change, match):
    with pytest.raises(ValueError, match=match):
        dataclasses.replace(rp.ReproduceSettings(), **change)


def test_new_targets_are_uniform_inside_the_circle():
    pts = rp._uniform_in_circle(4000, 0.14, seed=1)
    r = [p[1] for p in pts]
    assert max(r) <= 0.14
    # uniform in area: the fraction inside radius 0.07 is 1/4
    inner = sum(ri <= 0.07 for ri in r) / len(r)
    assert inner == pytest.approx(0.25, abs=0.03)
    assert rp._uniform_in_circle(5, 0.14, seed=1) == rp._uniform_in_circle(5, 0.14, seed=1)


def test_curve_interpolates_in_log_space():
    curve = [[0, 1e-2], [100, 1e-4]]
    assert rp._curve_at(curve, 50) == pytest.approx(1e-3)
    assert rp._curve_at(curve, 100) == pytest.approx(1e-4)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    summary = rp.reproduce(out, TINY, progress=False, log=lambda _: None)
    return out, summary


def test_tiny_run_writes_summary_and_figures(tiny_run):
    out, summary = tiny_run
    assert (out / rp.SUMMARY_MD).is_file()
    on_disk = json.loads((out / rp.SUMMARY_JSON).read_text())
    assert on_disk["rows"] == summary["rows"]
    md = (out / rp.SUMMARY_MD).read_text()
    for text in ("1.60 +- 0.83 mm", "0.75 +- 0.67 mm", "Fig. 7", "Fig. 10", "Fig. 11", "Fig. 12"):
        assert text in md
    want = {
        "fig4_learning_seed0.png",
        "fig5_potentials_seed0.png",
        "fig6_untrained_targets_seed0.png",
        "fig7_one_vs_two_rnn.png",
        "bptt_vs_node_perturbation.png",
        "fig8_new_targets_seed0.png",
        "fig9_latent_coordinates.png",
        "fig10_idw_vs_random.png",
        "fig11_latent_bases.png",
        "fig12_fault_tolerance.png",
    }
    assert want <= set(summary["figures"])
    for name in want:
        assert (out / "figures" / name).stat().st_size > 1000
    r = summary["results"]
    assert r["learning"]["episodes"] == [520]
    assert len(r["fig6"]["angles_deg"]) == 4
    assert all(abs(a / 45 - round(a / 45)) > 1e-6 for a in r["fig6"]["angles_deg"])
    assert set(r["floor"]) == {"table2-seed0", "default-seed0"}
    for row in summary["rows"]:
        assert row["meets"] in (True, False, None)
        assert all(math.isfinite(v) for v in r["learning"]["mean_error_mm_per_seed"])


def test_rerun_skips_finished_steps(tiny_run):
    out, summary = tiny_run
    logs = []
    again = rp.reproduce(out, TINY, progress=False, log=logs.append)
    assert any("done, reusing" in line for line in logs)
    assert not any(line.strip().endswith(": training") for line in logs)
    assert again["results"] == json.loads(json.dumps(summary["results"]))


def test_other_settings_in_the_same_directory_are_refused(tiny_run):
    out, _ = tiny_run
    with pytest.raises(ValueError, match="other settings"):
        rp.reproduce(out, dataclasses.replace(TINY, episodes=1040), log=lambda _: None)


def test_cli_rejects_unknown_device(tmp_path, capsys):
    assert main(["reproduce", "--out", str(tmp_path), "--device", "nonsense"]) == 2
    assert "--device" in capsys.readouterr().err
