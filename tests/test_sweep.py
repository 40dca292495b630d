"""``neuromotor sweep`` and the executors: grid parsing, the plan, resume/skip, failures, Ray.

The end-to-end sweep on a local Ray instance is skipped when Ray (the ``cluster`` extra) is not
installed; CI installs it.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
import torch

from neuromotor import sweep as sw
from neuromotor.cli import main
from neuromotor.config import override
from neuromotor.executors import (
    LocalExecutor,
    describe_error,
    make_executor,
    ray_task_resources,
)
from neuromotor.training import METRICS, TrainingConfig, load_checkpoint, train

# two updates of 24 episodes (8 targets x (2 noisy + 1 noise-free)), a checkpoint after each
TINY = [
    "learner.noise_draws=2",
    "episodes=48",
    "eval_every=24",
    "checkpoint_every=24",
    "compile_plant=false",
    "floor_iterations=0",
]
NO_RAY = "Ray is not installed (the cluster extra: pip install -e '.[cluster]')"


def _base() -> TrainingConfig:
    return override(TrainingConfig.make(), TINY)


def _corrupt(folder) -> None:
    folder.mkdir(parents=True)
    (folder / "checkpoint.pt").write_bytes(b"not a checkpoint")


def _csv(path) -> list[dict]:
    with path.open() as f:
        return list(csv.DictReader(f))


# ---------------------------------------------------------------------------- parsing
@pytest.mark.parametrize(
    "text, seeds",
    [("0-3", (0, 1, 2, 3)), ("7", (7,)), ("0,2,5", (0, 2, 5)), ("0-1, 10-11", (0, 1, 10, 11))],
)
def test_seeds_parse(text, seeds):
    assert sw.parse_seeds(text) == seeds


@pytest.mark.parametrize(
    "text, match",
    [
        ("3-1", "backwards"),
        ("0-2,1", r"\[1\] appear twice"),
        ("a", "'a'"),
        ("-1", "'-1'"),
        ("", "0-9"),
    ],  # fmt: skip
)
def test_bad_seeds_are_refused(text, match):
    with pytest.raises(ValueError, match=match):
        sw.parse_seeds(text)


def test_grid_splits_at_top_level_commas_only():
    a = sw.parse_grid("learner.step.lr=1e-3, 3e-3")
    assert a == sw.GridAxis("learner.step.lr", ("1e-3", "3e-3"))
    b = sw.parse_grid("task.start_posture_rad=[0.8,1.5],[0.9,1.6]")
    assert b.values == ("[0.8,1.5]", "[0.9,1.6]")
    c = sw.parse_grid('learner.step={"type":"PlainStep","eta":0.02},AdamStep')
    assert c.values == ('{"type":"PlainStep","eta":0.02}', "AdamStep")


@pytest.mark.parametrize(
    "text, match",
    [("learner.step.lr", "KEY=VALUE"), ("=1,2", "KEY=VALUE"), ("episodes=", "no empty value"),
     ("episodes=10,,20", "no empty value"), ("learner.step.lr=1e-3,0.001", "twice")],
)  # fmt: skip
def test_bad_grids_are_refused(text, match):
    with pytest.raises(ValueError, match=match):
        sw.parse_grid(text)


# ---------------------------------------------------------------------------- the plan
def test_plan_is_the_product_of_grid_and_seeds():
    grid = [sw.parse_grid("learner.step.lr=1e-3,3e-3"), sw.parse_grid("network=two-rnn,one-rnn")]
    runs = sw.plan(_base(), (4, 5), grid)
    assert len(runs) == 8
    assert [r.values for r in runs[:3]] == [
        {"learner.step.lr": "0.001", "network": "two-rnn", "seed": "4"},
        {"learner.step.lr": "0.001", "network": "two-rnn", "seed": "5"},
        {"learner.step.lr": "0.001", "network": "one-rnn", "seed": "4"},
    ]
    assert runs[0].name == "learner.step.lr=0.001,network=two-rnn,seed=4"
    assert runs[0].config.learner.step.lr == 1e-3 and runs[0].config.seed == 4
    assert runs[-1].config.network == "one-rnn" and runs[-1].config.learner.step.lr == 3e-3
    assert runs[0].config.episodes == 48  # the base's settings in every run
    assert len({r.name for r in runs}) == 8


def test_plan_names_lossy_values_with_a_hash():
    runs = sw.plan(_base(), (0,), [sw.parse_grid("task.start_posture_rad=[0.8,1.5],[0.9,1.5]")])
    a, b = (r.name for r in runs)
    assert a != b and "/" not in a and "[" not in a
    assert sw.plan(_base(), (0,), [sw.parse_grid("task.start_posture_rad=[0.8,1.5]")])[0].name == a


@pytest.mark.parametrize(
    "grid, match",
    [
        (["learner.step.lrr=1e-3"], "unknown key 'learner.step.lrr'"),
        (["learner.step.lr=1e-3,-1"], r"run learner.step.lr=-1, seed=0: learner.step.lr"),
        (["episodes=10,ten"], "episodes: expected an integer"),
        (["seed=1,2"], "--seeds"),
        (["episodes=10", "episodes=20"], "given twice"),
        (["task.start_posture_rad=[0.9,1.6]"], "outside the reachable workspace"),
    ],
)
def test_plan_checks_every_run_before_any_work(grid, match):
    with pytest.raises(ValueError, match=match):
        sw.plan(_base(), (0,), [sw.parse_grid(g) for g in grid])


def test_plan_refuses_two_runs_of_one_configuration():
    with pytest.raises(ValueError, match="same configuration"):
        sw.plan(_base(), (0,), [sw.parse_grid("checkpoint_every=24,24.0")])


def test_a_folder_of_another_run_is_refused_before_anything_is_written(tmp_path):
    base = _base()
    run = sw.plan(base, (0,))[0]
    (tmp_path / run.name).mkdir()
    other = override(run.config, ["episodes=96"]).to_dict()
    (tmp_path / run.name / METRICS).write_text(json.dumps({"config": other}))
    with pytest.raises(ValueError, match="another configuration.*episodes: stored 96, now 48"):
        sw.sweep(tmp_path, base, (0,), executor="local", log=lambda _: None)
    assert sorted(p.name for p in tmp_path.iterdir()) == [run.name]


# ---------------------------------------------------------------------------- executors
def test_ray_task_resources():
    cpu, cuda = torch.device("cpu"), torch.device("cuda")
    assert ray_task_resources(cpu, None) == {"num_cpus": 1}
    assert ray_task_resources(cuda, None) == {"num_cpus": 1, "num_gpus": 1.0}
    assert ray_task_resources(cuda, 0.25) == {"num_cpus": 1, "num_gpus": 0.25}
    assert ray_task_resources(cuda, 2) == {"num_cpus": 1, "num_gpus": 2.0}
    for device, share, match in [
        (torch.device("cuda:1"), None, "without an index"),
        (cuda, 0.0, "> 0"),
        (cuda, 1.5, "whole number"),
        (cpu, 0.5, "for --device cuda"),
        (torch.device("mps"), None, "cpu or cuda"),
    ]:
        with pytest.raises(ValueError, match=match):
            ray_task_resources(device, share)


def test_describe_error_unwraps_a_task_error():
    class TaskError(Exception):  # the shape of ray.exceptions.RayTaskError
        def __init__(self, cause):
            super().__init__("ray::train_job() (pid=1)\n  Traceback ...\n" + str(cause))
            self.cause = cause

    err = TaskError(ValueError("checkpoint 'x' is corrupt\nor unreadable"))
    assert describe_error(err) == "ValueError: checkpoint 'x' is corrupt or unreadable"
    assert describe_error(RuntimeError("x" * 1000)).endswith("...")
    assert len(describe_error(RuntimeError("x" * 1000))) == 400


def test_executor_options_belong_to_their_kind():
    with pytest.raises(ValueError, match="address is for the ray executor"):
        make_executor("local", address="head:6379")
    with pytest.raises(ValueError, match="workers is for the local executor"):
        make_executor("ray", workers=2)
    with pytest.raises(ValueError, match="executor must be one of"):
        make_executor("slurm")


def test_an_address_without_a_cluster_fails_at_once():
    import socket

    from neuromotor.executors import check_reachable

    with socket.socket() as s:  # a free port on the loopback, nothing listening
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(ValueError, match=f"cannot reach a Ray cluster at '127.0.0.1:{port}'"):
        check_reachable(f"127.0.0.1:{port}")
    with pytest.raises(ValueError, match="cannot reach"):
        check_reachable(f"ray://127.0.0.1:{port}")
    check_reachable("auto")  # left to Ray


def test_a_loopback_address_that_ray_dials_elsewhere_fails_at_once(monkeypatch):
    """Ray dials 127.0.0.1:PORT as this machine's outward address; a head bound to the loopback
    does not listen there and Ray would retry for ever. Here the dialed address is another
    loopback port where nothing listens, and the executor refuses at once, naming both."""
    import socket

    ray = pytest.importorskip("ray", reason=NO_RAY)
    from neuromotor import executors

    with socket.socket() as head, socket.socket() as free:
        head.bind(("127.0.0.1", 0))
        head.listen()
        free.bind(("127.0.0.1", 0))
        given = f"127.0.0.1:{head.getsockname()[1]}"
        dialed = f"127.0.0.1:{free.getsockname()[1]}"
        free.close()  # nothing listens at the dialed address
        monkeypatch.setattr(executors, "ray_dialed_address", lambda a: dialed if a == given else a)
        monkeypatch.setattr(ray, "is_initialized", lambda: False)  # as in a fresh command
        monkeypatch.setattr(ray, "init", lambda **kw: pytest.fail("ray.init was called"))
        with pytest.raises(ValueError) as err:
            executors.RayExecutor("cpu", given)
    msg = str(err.value)
    assert f"cannot reach a Ray cluster at {given!r}: Ray dials it as {dialed!r}" in msg
    assert "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0" in msg


def test_ray_dialed_address_keeps_what_ray_keeps(monkeypatch):
    pytest.importorskip("ray", reason=NO_RAY)
    from ray._private import ray_constants

    from neuromotor.executors import ray_dialed_address

    for address in ("head:6379", "ray://127.0.0.1:10001", "auto"):
        assert ray_dialed_address(address) == address
    monkeypatch.setattr(ray_constants, "ENABLE_RAY_CLUSTER", False)  # the variable set to 0
    assert ray_dialed_address("127.0.0.1:6379") == "127.0.0.1:6379"


def test_ray_is_not_imported_with_the_package():
    code = (
        "import sys, neuromotor, neuromotor.cli, neuromotor.sweep, neuromotor.executors, "
        "neuromotor.reproduce; print('ray' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# ---------------------------------------------------------------------------- local runs
def test_local_sweep_skips_finished_runs_and_reports_a_failed_one(tmp_path):
    base = _base()
    done, bad = sw.plan(base, (0, 1))
    (tmp_path / done.name).mkdir()
    metrics = {
        "config": done.config.to_dict(),
        "mean_error_mm": 0.8,
        "episodes": 48,
        "wall_time_s": 5.0,
        "first_episode_below_mm": {"10": 0, "1": 24},
        "eval_curve": [{"episode": 0, "wall_time_s": 0.0}, {"episode": 24, "wall_time_s": 2.5}],
    }
    (tmp_path / done.name / METRICS).write_text(json.dumps(metrics))
    _corrupt(tmp_path / bad.name)
    logs = []
    summary = sw.sweep(tmp_path, base, (0, 1), executor="local", workers=1, progress=False,
                       log=logs.append)  # fmt: skip
    assert "2 runs, 1 finished before, 1 to run" in logs[0]
    assert summary["finished"] == 1 and summary["failed"] == 1
    rows = _csv(tmp_path / sw.SWEEP_CSV)
    assert [r["seed"] for r in rows] == ["0", "1"]
    assert rows[0]["status"] == "done" and float(rows[0]["final_error_mm"]) == 0.8
    assert rows[0]["episodes_to_1mm"] == "24" and float(rows[0]["wall_time_to_1mm_s"]) == 2.5
    assert rows[1]["status"] == "failed" and rows[1]["final_error_mm"] == ""
    assert rows[1]["error"].startswith("ValueError: checkpoint") and "corrupt" in rows[1]["error"]
    md = (tmp_path / sw.SWEEP_MD).read_text()
    assert "1 finished, 1 failed" in md and "corrupt" in md
    assert (tmp_path / sw.SWEEP_FIGURE).stat().st_size > 1000
    record = json.loads((tmp_path / sw.SWEEP_JSON).read_text())
    assert record["base_changes"]["episodes"] == 48 and record["seeds"] == [0, 1]


_PLANTED = "planted failure in the middle of training"
# smaller still, for a test of seconds: 4 targets, 20 neurons; two updates of 12 episodes
SMALL = [
    *(s for s in TINY if not s.startswith(("episodes=", "eval_every=", "checkpoint_every="))),
    "task.n_targets=4",
    "n_neurons=20",
    "episodes=24",
    "eval_every=12",
    "checkpoint_every=12",
]


def _train_job_failing_seed_0(folder, config, device, progress, position=None):
    """``train_job`` in a worker process, but seed 0 raises in the middle of its training: after
    its first update and checkpoint (episode 12 of 24), before its second checkpoint."""
    from neuromotor.training import CHECKPOINT

    torch.set_num_threads(1)
    cfg = TrainingConfig.from_dict(config)

    def fail(loop):
        if cfg.seed == 0 and loop["episodes"] >= 24:
            raise RuntimeError(f"{_PLANTED} at episode {loop['episodes']}")

    d = Path(folder)
    return train(cfg, d, resume=(d / CHECKPOINT).exists(), progress=progress, device=device,
                 callback=fail)  # fmt: skip


class _FailingLocalExecutor(LocalExecutor):
    """Local worker processes that run `_train_job_failing_seed_0` instead of ``train_job``."""

    def submit(self, folder, config):
        f = self._pool.submit(
            _train_job_failing_seed_0, str(folder), config.to_dict(), str(self.device), False
        )
        self._futures.append(f)
        return f


def test_a_run_raising_mid_training_is_reported_the_others_finish_and_a_rerun_resumes_it(
    tmp_path, monkeypatch
):
    """Local processes, no Ray: seed 0 raises after its first checkpoint; seed 1, next in the
    same worker process, still trains to its end. The same call again resumes seed 0 from its
    checkpoint and leaves seed 1 as it was."""
    from neuromotor import executors

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError: none is needed
    base = override(TrainingConfig.make(), SMALL)
    bad, ok = sw.plan(base, (0, 1))
    made = []

    def failing_executor(kind, **options):
        made.append(kind)
        return _FailingLocalExecutor(1, options["device"], progress=False)  # one after the other

    logs = []
    with monkeypatch.context() as m:
        m.setattr(executors, "make_executor", failing_executor)
        summary = sw.sweep(tmp_path, base, (0, 1), progress=False, log=logs.append)
    assert made == ["local"]  # the default executor
    error = f"RuntimeError: {_PLANTED} at episode 24"
    assert summary["finished"] == 1 and summary["failed"] == 1
    assert [r["status"] for r in summary["runs"]] == ["failed", "done"]
    assert summary["runs"][0]["error"] == error and summary["runs"][1]["error"] == ""
    assert logs[-2:] == [f"{bad.name}: FAILED, {error}", logs[-1]]  # the failure, then seed 1
    assert logs[-1].startswith(f"{ok.name}: ") and "after 24 episodes" in logs[-1]
    rows = _csv(tmp_path / sw.SWEEP_CSV)
    assert [(r["status"], r["error"]) for r in rows] == [("failed", error), ("done", "")]
    assert rows[0]["final_error_mm"] == "" and int(rows[1]["episodes"]) == 24
    md = (tmp_path / sw.SWEEP_MD).read_text()
    assert "1 finished, 1 failed" in md and error in md
    assert json.loads((tmp_path / sw.SWEEP_JSON).read_text())["failed"] == 1
    finished = json.loads((tmp_path / ok.name / METRICS).read_text())
    assert finished["episodes"] == 24 and finished["updates"] == 2
    assert not (tmp_path / bad.name / METRICS).exists()
    stopped = load_checkpoint(tmp_path / bad.name)[1]["loop"]  # the checkpoint before the raise
    assert stopped["episodes"] == 12 and stopped["updates"] == 1 and stopped["update_curve"]
    stamp = (tmp_path / ok.name / METRICS).stat().st_mtime_ns

    logs = []
    again = sw.sweep(tmp_path, base, (0, 1), workers=1, progress=False, log=logs.append)
    assert "2 runs, 1 finished before, 1 to run" in logs[0]
    assert again["finished"] == 2 and again["failed"] == 0
    assert (tmp_path / ok.name / METRICS).stat().st_mtime_ns == stamp  # not trained again
    assert again["runs"][1] == summary["runs"][1]
    resumed = json.loads((tmp_path / bad.name / METRICS).read_text())
    assert resumed["episodes"] == 24 and resumed["updates"] == 2
    # resumed, not restarted: its first update is the stored one, with that session's wall time
    assert resumed["update_curve"][0] == stopped["update_curve"][0]
    assert [e["episode"] for e in resumed["eval_curve"]] == [0, 12, 24]
    rows = _csv(tmp_path / sw.SWEEP_CSV)
    assert [(r["status"], r["error"]) for r in rows] == [("done", ""), ("done", "")]
    assert float(rows[0]["final_error_mm"]) == pytest.approx(resumed["mean_error_mm"])
    assert "2 finished, 0 failed" in (tmp_path / sw.SWEEP_MD).read_text()


# ---------------------------------------------------------------------------- the CLI
@pytest.mark.parametrize(
    "args, match",
    [
        (["--grid", "learner.step.lrr=1e-3,3e-3"], "learner.step.lrr"),
        (["--set", "learner.step.lrr=1e-3"], "learner.step.lrr"),
        (["--grid", "episodes=10,x"], "episodes"),
        (["--set", "seed=3"], "--seeds"),
        (["--set", "episodes=10", "--grid", "episodes=20,30"], "episodes is given by both"),
        (["--seeds", "3-1"], "backwards"),
        (["--executor", "local", "--address", "head:6379"], "--address is for --executor ray"),
        (["--executor", "ray", "--workers", "2"], "--workers is for --executor local"),
        (["--executor", "local", "--gpus-per-run", "0.5"], "--gpus-per-run"),
        (["--device", "cuda"], "--device 'cuda'"),
        (["--device", "gpu0"], "--device must be a torch device"),
    ],
)
def test_cli_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, args, match):
    out = tmp_path / "sweep"
    assert main(["sweep", "--out", str(out), "--executor", "local", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("neuromotor: error:") and match in err and err.count("\n") == 1
    assert not out.exists()


def test_ray_options_are_checked_before_anything_is_written(tmp_path, monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    for device, share, match in [("cuda:1", None, "without an index"), ("cuda", 0, "> 0")]:
        with pytest.raises(ValueError, match=match):
            sw.sweep(tmp_path / "s", _base(), (0,), executor="ray", device=device,
                     gpus_per_run=share)  # fmt: skip
    assert not (tmp_path / "s").exists()


def test_cli_without_ray_names_the_extra(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    assert main(["sweep", "--seeds", "0-1", "--executor", "ray", "--out", str(tmp_path / "s")]) == 2
    assert 'pip install "neuromotor[cluster]"' in capsys.readouterr().err
    assert main(["reproduce", "--quick", "--executor", "ray", "--out", str(tmp_path / "r")]) == 2
    assert "neuromotor[cluster]" in capsys.readouterr().err
    assert not (tmp_path / "s").exists() and not (tmp_path / "r").exists()


def test_cli_sweep_runs_on_local_processes_unless_told_ray(tmp_path, capsys):
    from neuromotor.cli import build_parser

    parse = build_parser().parse_args
    assert parse(["sweep", "--out", "s"]).executor == "local"  # no Ray needed by default
    assert parse(["sweep", "--out", "s", "--executor", "ray"]).executor == "ray"
    assert main(["sweep", "--out", str(tmp_path / "s"), "--address", "127.0.0.1:6379"]) == 2
    err = capsys.readouterr().err
    assert "--address is for --executor ray (the executor is 'local')" in err
    assert "add --executor ray" in err and "'127.0.0.1:6379'" in err


def test_cli_dry_run_lists_the_runs(tmp_path, capsys):
    args = ["sweep", "--seeds", "0-2", "--grid", "learner.step.lr=1e-3,3e-3", "--dry-run"]
    assert main([*args, "--out", str(tmp_path / "s")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "learner.step.lr=0.001,seed=0" and lines[-1] == "6 runs"
    assert not (tmp_path / "s").exists()


def test_reproduce_checks_its_executor_before_writing(tmp_path, capsys):
    from neuromotor.reproduce import reproduce

    with pytest.raises(ValueError, match="executor must be one of"):
        reproduce(tmp_path / "a", executor="slurm", log=lambda _: None)
    with pytest.raises(ValueError, match="address is for executor='ray'"):
        reproduce(tmp_path / "b", address="head:6379", log=lambda _: None)
    assert main(["reproduce", "--out", str(tmp_path / "c"), "--address", "head:6379"]) == 2
    assert "--address is for --executor ray" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


# ---------------------------------------------------------------------------- on Ray
class _Stop(Exception):
    pass


def _ray_env(root: Path, temp: str | None = None) -> dict:
    """Environment of the Ray processes that these tests start: on the loopback only, and
    asking no cloud metadata service.

    - ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``: otherwise Ray replaces 127.0.0.1, in an address
      and in ``--node-ip-address``, by this machine's outward address. A driver given
      ``--address 127.0.0.1:PORT`` then dials that address, where a head bound to the loopback
      does not listen, and retries for ever: the cluster test's hang.
    - ``HOME`` holding a ``ray_bootstrap_config.yaml``: a head's usage-stats module, started
      even with usage stats off, reads ``~/ray_bootstrap_config.yaml`` and, when there is none,
      asks the cloud metadata addresses (169.254.169.254) which cloud it runs on.
    - ``RAY_TMPDIR``: ``temp`` (`ray_temp`), where given, in place of the shared /tmp/ray.
    """
    home = root / "home"
    home.mkdir(parents=True, exist_ok=True)
    (home / "ray_bootstrap_config.yaml").write_text("provider:\n  type: local\n")
    return {
        "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
        "HOME": str(home),
        "RAY_USAGE_STATS_ENABLED": "0",
        **({"RAY_TMPDIR": temp} if temp else {}),
    }


@pytest.fixture
def ray_temp():
    """A temp dir for the Ray processes of one test, removed after it: not the /tmp/ray that
    every Ray on the machine shares, and short (Ray's socket paths must fit in 107 bytes)."""
    temp = tempfile.mkdtemp(prefix="nm-ray-")
    yield temp
    shutil.rmtree(temp, ignore_errors=True)


@pytest.fixture(scope="module")
def ray_session(tmp_path_factory):
    env = _ray_env(tmp_path_factory.mktemp("ray"))
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)  # inherited by the instance's processes, started by ray.init
    try:
        ray = pytest.importorskip("ray", reason=NO_RAY)
        from ray._private import ray_constants

        cluster_flag = ray_constants.ENABLE_RAY_CLUSTER  # read from the variable at import
        ray_constants.ENABLE_RAY_CLUSTER = False  # here too, should Ray be imported already
        # address="local": a new instance, whatever cluster /tmp/ray/ray_current_cluster names;
        # a temp dir of its own, not the shared /tmp/ray (short: socket paths fit 107 bytes)
        temp = tempfile.mkdtemp(prefix="nm-ray-")
        ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level="WARNING",
                 _temp_dir=temp)  # fmt: skip
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    assert ray._private.worker.global_worker.node.node_ip_address == "127.0.0.1"
    yield ray
    ray.shutdown()
    ray_constants.ENABLE_RAY_CLUSTER = cluster_flag
    shutil.rmtree(temp, ignore_errors=True)


@pytest.fixture(scope="module")
def ray_sweep(ray_session, tmp_path_factory):
    """Seed 0 trains from scratch, seed 1 resumes an interrupted run, seed 2 fails."""
    out = tmp_path_factory.mktemp("sweep")
    base = _base()
    runs = sw.plan(base, (0, 1, 2))

    def stop(loop):
        if loop["episodes"] >= 48:  # after the checkpoint at 24, before the one at 48
            raise _Stop

    with pytest.raises(_Stop):
        train(runs[1].config, out / runs[1].name, progress=False, figures=False, callback=stop)
    interrupted = load_checkpoint(out / runs[1].name)[1]["loop"]
    _corrupt(out / runs[2].name)
    logs = []
    summary = sw.sweep(out, base, (0, 1, 2), executor="ray", progress=False, log=logs.append)
    return out, runs, summary, interrupted, logs


def test_ray_sweep_trains_resumes_and_reports_the_failure(ray_sweep):
    out, runs, summary, interrupted, logs = ray_sweep
    assert any(line.startswith("runs on: Ray ") for line in logs)
    assert [r["status"] for r in summary["runs"]] == ["done", "done", "failed"]
    assert "corrupt" in summary["runs"][2]["error"]
    fresh = json.loads((out / runs[0].name / METRICS).read_text())
    resumed = json.loads((out / runs[1].name / METRICS).read_text())
    assert fresh["episodes"] == resumed["episodes"] == 48 and resumed["updates"] == 2
    # the resumed run continued the interrupted one: its first evaluation is the stored one
    assert resumed["eval_curve"][0] == interrupted["eval_curve"][0]
    assert [e["episode"] for e in resumed["eval_curve"]] == [0, 24, 48]
    rows = _csv(out / sw.SWEEP_CSV)
    assert float(rows[0]["final_error_mm"]) == pytest.approx(fresh["mean_error_mm"])
    assert int(rows[1]["episodes"]) == 48
    assert (out / sw.SWEEP_FIGURE).stat().st_size > 1000
    for name in ("checkpoint.pt", "fig4_learning.png"):
        assert (out / runs[0].name / name).is_file()


def test_ray_sweep_rerun_skips_finished_runs(ray_sweep):
    out, runs, summary, _, _ = ray_sweep
    stamp = (out / runs[0].name / METRICS).stat().st_mtime_ns
    logs = []
    again = sw.sweep(out, _base(), (0, 1, 2), executor="ray", progress=False, log=logs.append)
    assert "3 runs, 2 finished before, 1 to run" in logs[0]
    assert (out / runs[0].name / METRICS).stat().st_mtime_ns == stamp
    assert [r["status"] for r in again["runs"]] == ["done", "done", "failed"]
    assert again["runs"][:2] == summary["runs"][:2]


def test_ray_refuses_gpu_runs_on_a_cluster_without_gpus(ray_session, monkeypatch):
    from neuromotor.executors import RayExecutor

    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    with pytest.raises(ValueError, match="has 0 GPU"):
        RayExecutor("cuda", gpus_per_run=0.5)
    assert ray_session.is_initialized()  # a session it did not start is left running


@pytest.mark.slow
def test_reproduce_sends_its_training_runs_to_ray(ray_session, tmp_path):
    from neuromotor import reproduce as rp

    settings = override(
        rp.ReproduceSettings.quick(),
        {"learning.episodes": 520, "learning.eval_every": 520, "compare.episodes": 520,
         "bptt.episodes": 16, "untrained_targets.n_targets": 4, "generalization.iterations": 2,
         "generalization.new_targets": 3, "generalization.long_iterations": 3,
         "generalization.popsize": 4, "generalization.targets_per_circle": 2,
         "generalization.circle_radii_m": (0.1, 0.06), "fault_tolerance.norms": (1.0, 4.0),
         "fault_tolerance.targets": 1, "floor.iterations": 1},
    )  # fmt: skip
    logs = []
    summary = rp.reproduce(tmp_path, settings, executor="ray", progress=False, log=logs.append)
    assert summary["executor"].startswith("Ray ")
    assert any("waiting for its worker" in line for line in logs)
    assert not any(line.strip().endswith(": training") for line in logs)  # none trained here
    assert (tmp_path / rp.SUMMARY_MD).is_file()


@pytest.mark.slow
@pytest.mark.parametrize("executor", ["local", "ray"])
def test_an_interrupted_sweep_continues_where_it_stopped(executor, tmp_path, ray_temp):
    """Ctrl-C (SIGINT to the command only), then the same command: the runs resume."""
    import signal
    import time

    if executor == "ray":
        pytest.importorskip("ray", reason=NO_RAY)
    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, **_ray_env(tmp_path, ray_temp), "PYTHONPATH": str(root),
           "MPLBACKEND": "Agg"}  # fmt: skip
    out = tmp_path / "sweep"
    settings = [s for s in TINY if not s.startswith("episodes=")] + ["episodes=480"]  # 20 updates
    sets = [a for s in settings for a in ("--set", s)]
    cmd = [sys.executable, "-m", "neuromotor", "sweep", "--seeds", "0-1", "--executor", executor,
           "--out", str(out), "--no-progress", *sets]  # fmt: skip
    runs = [out / r.name for r in sw.plan(override(TrainingConfig.make(), settings), (0, 1))]
    # a shell that starts the tests in the background without job control leaves SIGINT
    # ignored, and a Python started so never raises KeyboardInterrupt: give the command the
    # default disposition, as a terminal's Ctrl-C finds it
    proc = subprocess.Popen(
        cmd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    t0 = time.monotonic()
    while not all((d / "checkpoint.pt").exists() for d in runs):
        assert proc.poll() is None, proc.stdout.read().decode()[-2000:]
        assert time.monotonic() - t0 < 400, "no checkpoint within 400 s"
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=300) == 130, proc.stdout.read().decode()[-2000:]
    rows = _csv(out / sw.SWEEP_CSV)
    assert {r["status"] for r in rows} <= {"unfinished", "done"} and rows[0]["status"] != "done"
    stopped = {d: load_checkpoint(d)[1]["loop"] for d in runs if not (d / METRICS).exists()}
    assert stopped and all(0 < loop["episodes"] < 480 for loop in stopped.values())
    again = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stdout[-2000:] + again.stderr[-2000:]
    for d, loop in stopped.items():
        m = json.loads((d / METRICS).read_text())
        assert m["episodes"] == 480 and m["eval_curve"][0] == loop["eval_curve"][0]
    assert [r["status"] for r in _csv(out / sw.SWEEP_CSV)] == ["done", "done"]


def _stop(head: subprocess.Popen, grace_s: float = 90.0) -> None:
    """Stop a ``ray start --head --block`` started here: SIGTERM to it (it drains the node and
    stops the processes it started), then SIGKILL to its own process group after ``grace_s``.
    Not ``ray stop``, which stops every Ray process on the machine, others' included."""
    import signal

    if head.poll() is None:
        head.send_signal(signal.SIGTERM)
        try:
            head.wait(timeout=grace_s)
            return
        except subprocess.TimeoutExpired:
            pass
    try:
        os.killpg(head.pid, signal.SIGKILL)  # start_new_session: the group holds only its own
    except ProcessLookupError:
        pass
    head.wait(timeout=30)


@pytest.mark.slow
def test_sweep_on_an_existing_cluster_by_address(tmp_path, ray_temp):
    """``--executor ray --address``: the command joins a Ray cluster that ``ray start --head``
    runs on this machine's loopback, with a temp dir of its own. Bounded: 60 s for the head to
    listen, 300 s for the sweep, then the head is stopped whatever happened."""
    import socket
    import time

    pytest.importorskip("ray", reason=NO_RAY)
    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, **_ray_env(tmp_path, ray_temp), "PYTHONPATH": str(root),
           "MPLBACKEND": "Agg"}  # fmt: skip
    with socket.socket() as s:  # a free port on the loopback
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"127.0.0.1:{port}"
    log = tmp_path / "head.log"
    cmd = [sys.executable, "-m", "ray.scripts.scripts", "start", "--head", "--block",
           "--node-ip-address=127.0.0.1", f"--port={port}", "--num-cpus=2",
           f"--temp-dir={ray_temp}", "--include-dashboard=false",
           "--disable-usage-stats"]  # fmt: skip
    out = tmp_path / "sweep"
    sets = [a for s in TINY for a in ("--set", s)]
    # Ray's token authentication (its default): a token in the test's HOME, for head and driver
    subprocess.run([sys.executable, "-m", "ray.scripts.scripts", "get-auth-token", "--generate"],
                   env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, timeout=60,
                   check=True)  # fmt: skip
    with log.open("wb") as f:
        head = subprocess.Popen(
            cmd, env=env, stdout=f, stderr=subprocess.STDOUT, start_new_session=True
        )
    try:
        t0 = time.monotonic()
        while True:
            assert head.poll() is None, log.read_text()[-3000:]
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                assert time.monotonic() - t0 < 60, "the head did not listen within 60 s"
                time.sleep(0.5)
        proc = subprocess.run(
            [sys.executable, "-m", "neuromotor", "sweep", "--seeds", "0-1", "--executor", "ray",
             "--address", address, "--out", str(out), "--no-progress", *sets],
            env=env, capture_output=True, text=True, timeout=300,
        )  # fmt: skip
    finally:
        _stop(head)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert f"cluster {address}: 2 CPUs" in proc.stdout
    assert [r["status"] for r in _csv(out / sw.SWEEP_CSV)] == ["done", "done"]
    for r in sw.plan(_base(), (0, 1)):
        assert json.loads((out / r.name / METRICS).read_text())["episodes"] == 48
