"""``neuromotor reproduce``: settings, target sets, the summary table, reruns (a tiny run)."""

from __future__ import annotations

import json
import math

import pytest

from neuromotor import reproduce as rp
from neuromotor.cli import main
from neuromotor.config import override
from neuromotor.experiments._context import curve_at, uniform_in_circle

TINY = override(
    rp.ReproduceSettings.quick(),
    {
        "learning.episodes": 520,  # one update of the default rule (8 x 64 + 8 episodes)
        "learning.eval_every": 520,
        "compare.episodes": 520,
        "bptt.episodes": 16,
        "untrained_targets.n_targets": 4,
        "generalization.new_targets": 3,
        "generalization.iterations": 2,
        "generalization.long_iterations": 3,
        "generalization.popsize": 4,
        "generalization.targets_per_circle": 2,
        "generalization.circle_radii_m": (0.1, 0.06),
        "fault_tolerance.norms": (1.0, 4.0),
        "fault_tolerance.targets": 1,
        "floor.iterations": 1,
    },
)


@pytest.mark.parametrize(
    "change, match",
    [
        ({"seeds": ()}, "seeds"),
        ({"seeds": (0, 0)}, "seeds"),
        ({"seeds": (-1,)}, "seed"),
        ({"learning.episodes": 0}, "learning.episodes: episodes"),
        ({"generalization.popsize": 1}, "popsize"),
        ({"generalization.circle_radii_m": (0.15,)}, "radii"),
        ({"fault_tolerance.norms": (0.0,)}, "norms"),
        ({"learning.stop_at_error_mm": -1.0}, "stop_at_error_mm"),
        ({"floor.iterations": 0}, "iterations"),
        ({"fault_tolerance.targets": 3}, "targets"),
        ({"generalization.iterationz": 3}, "unknown key 'generalization.iterationz'"),
    ],
)
def test_bad_settings_raise(change, match):
    with pytest.raises(ValueError, match=match):
        override(rp.ReproduceSettings(), change)


def test_settings_round_trip_through_json():
    from neuromotor.config import decode

    s = override(rp.ReproduceSettings(), ["generalization.iterations=20", "seeds=[3,4]"])
    assert decode(rp.ReproduceSettings, json.loads(json.dumps(s.to_dict()))) == s
    assert s.generalization.iterations == 20 and s.seeds == (3, 4)


def test_new_targets_are_uniform_inside_the_circle():
    pts = uniform_in_circle(4000, 0.14, seed=1)
    r = [p[1] for p in pts]
    assert max(r) <= 0.14
    # uniform in area: the fraction inside radius 0.07 is 1/4
    inner = sum(ri <= 0.07 for ri in r) / len(r)
    assert inner == pytest.approx(0.25, abs=0.03)
    assert uniform_in_circle(5, 0.14, seed=1) == uniform_in_circle(5, 0.14, seed=1)


def test_curve_interpolates_in_log_space():
    curve = [[0, 1e-2], [100, 1e-4]]
    assert curve_at(curve, 50) == pytest.approx(1e-3)
    assert curve_at(curve, 100) == pytest.approx(1e-4)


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
    assert len(r["untrained_targets"]["angles_deg"]) == 4
    assert all(abs(a / 45 - round(a / 45)) > 1e-6 for a in r["untrained_targets"]["angles_deg"])
    assert set(r["floor"]) == {"table2-seed0", "default-seed0"}
    per_seed = r["learning"]["mean_error_mm_per_seed"]
    assert per_seed and all(math.isfinite(v) for v in per_seed)
    # the verdict follows from the measured numbers (every seed at or under 1.60 mm) ...
    fig4 = [row for row in summary["rows"] if "(Fig. 4)" in row["experiment"]]
    assert len(fig4) == 1 and fig4[0]["meets"] is all(e <= 1.60 for e in per_seed)
    # ... and the table says what each row's verdict is
    mark = {True: "yes", False: "**no**", None: "-"}
    for row in summary["rows"]:
        assert f"| {row['measured']} | {row['setting']} | {mark[row['meets']]} |" in md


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
        rp.reproduce(out, override(TINY, {"learning.episodes": 1040}), log=lambda _: None)


def test_cli_rejects_unknown_device(tmp_path, capsys):
    assert main(["reproduce", "--out", str(tmp_path), "--device", "nonsense"]) == 2
    assert "--device" in capsys.readouterr().err
