"""Where training runs execute: worker processes on this machine, or tasks on Ray.

``neuromotor sweep`` and ``neuromotor reproduce`` hand their training runs to an executor, an
object with one method that matters: ``submit(folder, config)`` starts ``train(config, folder)``
(resumed when the folder holds a checkpoint) somewhere and returns a
``concurrent.futures.Future`` whose result is the run's ``metrics.json`` dict. Two kinds:

- `LocalExecutor`: a pool of worker processes on this machine (``spawn``), one torch thread each;
  needs nothing beyond the core dependencies.
- `RayExecutor`: one Ray task per run (Ray is the optional ``cluster`` extra:
  ``pip install "neuromotor[cluster]"``), on a local Ray instance sized to the machine or on an
  existing cluster (``address``). Each task asks Ray for one CPU and, on a GPU, for
  ``gpus_per_run`` of a GPU; Ray picks the GPU and makes it the task's ``cuda`` device.

A run's folder is a normal run directory either way (checkpoint, metrics, figures), so a run
interrupted anywhere resumes from its checkpoint wherever it is submitted next. Ray is imported
only when a `RayExecutor` is made.
"""

from __future__ import annotations

import os
import signal
import time
from concurrent.futures import Future
from pathlib import Path

import torch

from .devices import resolve_device

__all__ = [
    "EXECUTORS",
    "LocalExecutor",
    "RayExecutor",
    "describe_error",
    "check_reachable",
    "make_executor",
    "ray_dialed_address",
    "require_ray",
    "train_job",
]

EXECUTORS = ("local", "ray")
RAY_EXTRA = 'pip install "neuromotor[cluster]"'
LOOPBACK_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"  # =0: Ray keeps 127.0.0.1 as it is


def train_job(folder: str, config: dict, device: str, progress: bool, position=None) -> dict:
    """One training run into ``folder`` (resumed if begun); returns its metrics dict.

    A top-level function, so that worker processes and Ray tasks can run it: it takes only
    plain data (the config as ``TrainingConfig.to_dict()``) and sets one torch thread.
    """
    from .training import CHECKPOINT, TrainingConfig, train

    torch.set_num_threads(1)
    d = Path(folder)
    return train(
        TrainingConfig.from_dict(config),
        d,
        resume=(d / CHECKPOINT).exists(),
        progress=progress,
        device=device,
        bar_position=position,
    )


def describe_error(exc: BaseException, limit: int = 400) -> str:
    """One line ``"Type: message"`` for a run's failure (a Ray task's error unwrapped)."""
    cause = getattr(exc, "cause", None)  # ray.exceptions.RayTaskError: the task's exception
    err = cause if isinstance(cause, BaseException) else exc
    text = " ".join(str(err).split()) or "(no message)"
    line = f"{type(err).__name__}: {text}"
    return line if len(line) <= limit else line[: limit - 3] + "..."


# ---------------------------------------------------------------------------- local
def _worker_init() -> None:
    """A worker leaves the terminal's process group and ignores SIGINT while idle: Ctrl-C
    reaches the driver only, which interrupts the running trainings once each (``train``
    installs its own handler while it runs: checkpoint, then stop)."""
    if hasattr(os, "setpgrp"):
        os.setpgrp()
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class LocalExecutor:
    """Training runs in ``workers`` worker processes on this machine.

    Args:
        workers: processes (each runs one training at a time with one torch thread).
        device: torch device of the runs.
        progress: progress bars of the runs (one line each).
    """

    kind = "local"

    def __init__(
        self, workers: int, device: str | torch.device = "cpu", progress: bool = True
    ) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        self.workers = workers
        self.device = resolve_device(device)
        self.progress = progress
        self._pool = ProcessPoolExecutor(
            workers, mp_context=multiprocessing.get_context("spawn"), initializer=_worker_init
        )
        self._futures: list[Future] = []

    def submit(self, folder: str | Path, config) -> Future:
        """Start ``train(config, folder)`` in a worker; the future's result is its metrics."""
        position = len(self._futures) % self.workers
        f = self._pool.submit(
            train_job, str(folder), config.to_dict(), str(self.device), self.progress, position
        )
        self._futures.append(f)
        return f

    def describe(self) -> str:
        return f"{self.workers} local worker process(es) on {self.device}"

    def shutdown(self, cancel: bool = False) -> None:
        """Wait for the workers to finish; with ``cancel`` (after a Ctrl-C or an error) the
        runs not yet started are dropped and the running ones interrupted: each writes its
        checkpoint after its current update and stops."""
        if cancel:
            for f in self._futures:
                f.cancel()  # the ones not started
            if any(not f.done() for f in self._futures):
                # the pool's worker processes (a private attribute of ProcessPoolExecutor)
                for p in list((getattr(self._pool, "_processes", None) or {}).values()):
                    if p.is_alive():
                        os.kill(p.pid, signal.SIGINT)
        self._pool.shutdown(wait=True, cancel_futures=cancel)
        self._futures = []


# ---------------------------------------------------------------------------- Ray
def require_ray():
    """The ``ray`` module; ImportError naming the extra to install when it is missing."""
    try:
        import ray
    except ImportError as exc:
        raise ImportError(
            f"Ray is not installed ({exc}); sweeps and --executor ray need the cluster extra: "
            f"{RAY_EXTRA}"
        ) from None
    return ray


def ray_task_resources(device: torch.device, gpus_per_run: float | None) -> dict:
    """Ray resources of one training task: one CPU, and a share of a GPU on ``cuda``.

    Args:
        device: the runs' device (``cpu`` or ``cuda``; Ray chooses the GPU, so no index).
        gpus_per_run: share of one GPU per run on ``cuda`` (None: 1; 0.25 packs four runs on
            each GPU). Must be None on the CPU.

    Raises:
        ValueError: a device index, another device type, or a share outside (0, 1] (or above
            1 but not whole).
    """
    if device.type == "cpu":
        if gpus_per_run is not None:
            raise ValueError(f"gpus_per_run is for --device cuda, got it with {str(device)!r}")
        return {"num_cpus": 1}
    if device.type != "cuda":
        raise ValueError(f"Ray runs train on cpu or cuda, got device {str(device)!r}")
    if device.index is not None:
        raise ValueError(
            f"device {str(device)!r}: under Ray each run gets the GPU Ray assigns it; give "
            "'cuda' without an index"
        )
    share = 1.0 if gpus_per_run is None else gpus_per_run
    if isinstance(share, bool) or not isinstance(share, int | float) or not share > 0:
        raise ValueError(f"gpus_per_run must be a number > 0, got {gpus_per_run!r}")
    if share > 1 and share != int(share):
        raise ValueError(f"gpus_per_run above 1 must be a whole number, got {gpus_per_run!r}")
    return {"num_cpus": 1, "num_gpus": float(share)}


def check_reachable(address: str, timeout_s: float = 5.0, *, given: str | None = None) -> None:
    """ValueError unless something listens at a ``host:port`` (or ``ray://host:port``) address.

    Ray itself retries an unreachable address for minutes, or for ever; this fails at once.
    ``auto`` and addresses without a port are left to Ray. ``given``: the address as the user
    gave it, when ``address`` is the one Ray dials for it (`ray_dialed_address`).
    """
    import socket

    rest = address.split("://", 1)[-1]
    host, sep, port = rest.rpartition(":")
    if not sep or not port.isdigit() or not host:
        return
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s).close()
    except OSError as exc:
        if given is not None and given != address:
            raise ValueError(
                f"cannot reach a Ray cluster at {given!r}: Ray dials it as {address!r} (it "
                f"replaces a loopback host by this machine's address) and nothing answers there "
                f"({exc}); a head that listens on the loopback only is reached with "
                f"{LOOPBACK_ENV}=0 set for the head and for this command"
            ) from None
        raise ValueError(
            f"cannot reach a Ray cluster at {address!r} ({exc}); start one there with "
            "'ray start --head' or check the address"
        ) from None


def ray_dialed_address(address: str) -> str:
    """The address that Ray's driver dials for ``address`` (``host:port``).

    Ray replaces a loopback host (``127.0.0.1``, ``localhost``, ``::1``) by this machine's
    outward address, unless ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` is set: a head started on
    the loopback only (``--node-ip-address=127.0.0.1`` under that variable) does not listen
    there. ``ray://`` addresses, ``auto`` and what Ray cannot read are returned as given.
    """
    if "://" in address or address.strip() in ("auto", "local"):
        return address
    require_ray()
    try:  # Ray's own function (private: where it is missing, the given address is checked)
        from ray._private.services import canonicalize_bootstrap_address

        return canonicalize_bootstrap_address(address) or address
    except Exception:
        return address


class RayExecutor:
    """One Ray task per training run.

    Args:
        device: ``"cpu"`` or ``"cuda"`` (each task's own GPU).
        address: an existing Ray cluster (``"ray://head:10001"``, ``"head:6379"`` or
            ``"auto"``); None starts a local Ray instance sized to this machine (all its CPUs
            and GPUs), stopped again by `shutdown`. A Ray session that this process already
            holds (``ray.is_initialized()``) is used as it is and left running.
        gpus_per_run: share of a GPU per run with ``cuda`` (default 1; see
            `ray_task_resources`).
        progress: progress bars inside the tasks (their output is forwarded to this process;
            off by default, one line per run is clearer).
        num_cpus: CPUs of the local instance (None: Ray counts them; tests use 2).
        ship_code: send this process's ``neuromotor`` package to the cluster with the tasks
            (Ray ``runtime_env`` ``py_modules``), so that the nodes run the same code and need
            only the dependencies; None: only with ``address``.

    Raises:
        ImportError: Ray is not installed (the message names the extra).
        ValueError: a bad device or share, or a cluster without the GPUs the runs ask for.
    """

    kind = "ray"

    def __init__(
        self,
        device: str | torch.device = "cpu",
        address: str | None = None,
        *,
        gpus_per_run: float | None = None,
        progress: bool = False,
        num_cpus: int | None = None,
        ship_code: bool | None = None,
    ) -> None:
        if address is not None and (not isinstance(address, str) or not address.strip()):
            raise ValueError(f"address must be a Ray address such as head:6379, got {address!r}")
        try:
            dev = torch.device(device)
        except (RuntimeError, TypeError):
            raise ValueError(f"device must be cpu or cuda, got {device!r}") from None
        if dev.type not in ("cpu", "cuda"):
            raise ValueError(f"Ray runs train on cpu or cuda, got device {str(dev)!r}")
        self.resources = ray_task_resources(dev, gpus_per_run)
        if address is None and dev.type == "cuda":
            dev = resolve_device(dev)  # a local instance: the GPU must be here
        self.device, self.progress = dev, progress
        ray = require_ray()
        self._ray = ray
        self._owned = not ray.is_initialized()
        if self._owned:
            ship = address is not None if ship_code is None else ship_code
            kwargs = {"include_dashboard": False, "logging_level": "WARNING"}
            if address is not None:
                check_reachable(address)
                # Ray may dial another address (a loopback host replaced), and then retries an
                # unreachable one for ever: that one must answer too
                check_reachable(ray_dialed_address(address), given=address)
                kwargs["address"] = address
            else:
                # a new local instance: Ray would otherwise join whatever cluster its
                # /tmp/ray/ray_current_cluster names (a stale one after `ray stop` included)
                kwargs["address"] = "local"
                if num_cpus is not None:
                    kwargs["num_cpus"] = num_cpus
            if ship:
                kwargs["runtime_env"] = {"py_modules": [str(Path(__file__).resolve().parent)]}
            t0 = time.perf_counter()
            try:
                ray.init(**kwargs)
            except ConnectionError as exc:  # an address with no cluster behind it
                raise ValueError(f"cannot reach a Ray cluster at {address!r}: {exc}") from None
            self.startup_s = time.perf_counter() - t0
        else:
            self.startup_s = 0.0
        self.address = address
        self._refs: list = []
        try:
            self._check_resources()
        except ValueError:
            self.shutdown()
            raise
        self._remote = ray.remote(train_job).options(max_retries=1, **self.resources)

    def _check_resources(self) -> None:
        have = self._ray.cluster_resources()
        need_gpu = self.resources.get("num_gpus", 0)
        if need_gpu and have.get("GPU", 0) < need_gpu:
            raise ValueError(
                f"--device cuda: the Ray cluster has {have.get('GPU', 0):g} GPU(s), a run asks "
                f"for {need_gpu:g}"
            )
        if have.get("CPU", 0) < 1:
            raise ValueError("the Ray cluster has no CPU to run a training task on")

    def submit(self, folder: str | Path, config) -> Future:
        """Start ``train(config, folder)`` as a Ray task; the future's result is its metrics.

        ``folder`` must be a path that the node running the task can write (on a cluster: a
        shared file system).
        """
        ref = self._remote.remote(
            str(Path(folder).resolve()), config.to_dict(), str(self.device), self.progress
        )
        self._refs.append(ref)
        return ref.future()

    @property
    def workers(self) -> int:
        """How many runs the cluster's resources fit at once."""
        r = self._ray.cluster_resources()
        n = r.get("CPU", 0) // self.resources["num_cpus"]
        if "num_gpus" in self.resources:
            n = min(n, r.get("GPU", 0) // self.resources["num_gpus"])
        return max(1, int(n))

    def describe(self) -> str:
        r = self._ray.cluster_resources()
        where = f"cluster {self.address}" if self.address else "local Ray instance"
        gpus = f", {r.get('GPU', 0):g} GPUs" if r.get("GPU") else ""
        return (
            f"Ray {self._ray.__version__}, {where}: {r.get('CPU', 0):g} CPUs{gpus}; "
            f"runs on {self.device}"
        )

    def shutdown(self, cancel: bool = False, grace_s: float = 120.0) -> None:
        """With ``cancel``, interrupt the unfinished tasks (a running training writes its
        checkpoint after its current update, within ``grace_s``); then stop the local instance
        this executor started."""
        ray = self._ray
        if cancel and self._refs:
            pending = ray.wait(self._refs, num_returns=len(self._refs), timeout=0)[1]
            for ref in pending:
                ray.cancel(ref)  # SIGINT in the task: train() checkpoints and stops
            if pending:
                ray.wait(pending, num_returns=len(pending), timeout=grace_s)
        self._refs = []
        if self._owned and ray.is_initialized():
            ray.shutdown()


def make_executor(
    kind: str,
    *,
    device: str | torch.device = "cpu",
    workers: int | None = None,
    address: str | None = None,
    gpus_per_run: float | None = None,
    progress: bool = True,
):
    """A `LocalExecutor` (``kind="local"``, ``workers`` processes: default the CPU count) or
    a `RayExecutor` (``kind="ray"``).

    Raises:
        ValueError: an unknown kind, or an option the kind does not take (``address`` and
            ``gpus_per_run`` are Ray's, ``workers`` the local pool's).
    """
    if kind == "local":
        if address is not None:
            raise ValueError("address is for the ray executor, not the local one")
        if gpus_per_run is not None:
            raise ValueError("gpus_per_run is for the ray executor, not the local one")
        return LocalExecutor(workers or os.cpu_count() or 1, device, progress)
    if kind == "ray":
        if workers is not None:
            raise ValueError("workers is for the local executor; Ray sizes itself to the cluster")
        return RayExecutor(device, address, gpus_per_run=gpus_per_run)
    raise ValueError(f"executor must be one of {EXECUTORS}, got {kind!r}")
