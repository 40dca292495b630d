"""The arm's record-free rollout compiled ahead of time for one batch size (AOTInductor).

``Arm.compile`` (``torch.compile``) keeps its kernels on disk, but a new process still traces the
step again with Dynamo and looks its graphs up: 4-5 s before the first compiled step, more than
the whole gradient search of 40 targets costs eagerly. AOTInductor writes the compiled step into
a package (a shared library and its weights, ``.pt2``) that a later process loads in tens of
milliseconds, with no tracing.

`aot_plant` exports ``chunk_steps`` consecutive steps of the arm's batch-last step
(``torch.export``), compiles them with ``torch._inductor.aoti_compile_and_package`` into
``<cache>/aot/plant-<key>.pt2`` (`aot_package_path`; the key is a hash of the arm's buffers,
its classes, dt, sub-steps, the batch, the chunk, the dtype, the torch version and the machine),
and installs the loaded package as the arm's compiled rollout: ``Arm.rollout(record=False)`` of
exactly ``batch`` rows then runs it; other batch sizes run the same step eagerly (the package
checks no shapes: it would return ``batch`` rows whatever it is given). Callers roll out in calls
of exactly ``batch`` rows (`LatentProblem`'s ``batch_rows``). The first build takes minutes of
CPU (5.6 min on a shared 2-core machine for 40 rows and 10 steps per call); later processes load
the package.

The compiled step differs from the eager one by rounding (float32: about 4e-7 rad in the joint
angles after a reach), so a search with it gives slightly different numbers than an eager one;
it is used only when asked for (``generalize(compile_plant="aot")``).
"""

from __future__ import annotations

import hashlib
import os
import platform
import sys
import warnings
from pathlib import Path

import torch

from ..plant import _batch_last
from ..plant.arm import Arm, ArmState, _Compiled
from ..plant.compile_cache import cache_dir, use_persistent_cache

__all__ = ["aot_package_path", "aot_plant"]

_CHUNK_STEPS = 10


def aot_package_path(
    arm: Arm, batch: int, dtype: torch.dtype, chunk_steps: int = _CHUNK_STEPS
) -> Path:
    """Where the package of ``arm``'s step for ``batch`` rows of ``dtype`` is kept."""
    h = hashlib.sha256()
    for name, buf in sorted(arm.named_buffers()):
        h.update(name.encode())
        h.update(buf.detach().to(device="cpu", dtype=torch.float64).contiguous().numpy().tobytes())
    parts = [type(x).__name__ for x in (arm.tendon, arm.muscles, arm.geometry, arm.skeleton)]
    parts += [type(arm.integrator).__name__, repr(arm.dt), str(arm.substeps)]
    parts += [str(batch), str(chunk_steps), str(dtype), torch.__version__, platform.machine()]
    h.update("|".join(parts).encode())
    return cache_dir().parent / "aot" / f"plant-{h.hexdigest()[:20]}.pt2"


class _Chunk(torch.nn.Module):
    """``chunk_steps`` batch-last steps of the arm, for ``torch.export``."""

    def __init__(self, arm: Arm, chunk_steps: int) -> None:
        super().__init__()
        self._arm = [arm]  # not a submodule: its buffers are constants of the graph
        self.chunk_steps = chunk_steps

    def forward(self, q, qd, a, l_m, u):  # (2, B), (2, B), (M, B), (M, B) or None, (K, M, B)
        s = ArmState(q, qd, a, l_m)
        for k in range(self.chunk_steps):
            s = self._arm[0]._step(s, u[k], True)[0]
        return s.q, s.qd, s.activation, s.fiber_length


def aot_plant(
    arm: Arm,
    start: ArmState,
    chunk_steps: int = _CHUNK_STEPS,
    build: bool = True,
    path: str | Path | None = None,
) -> Path | None:
    """Install the ahead-of-time compiled rollout of ``arm`` for the batch of ``start``.

    Args:
        arm: the arm (its batch-last step: the library's tendons, muscles, geometry, skeleton).
        start: an initial state of the batch to compile for (its rows set the batch size, its
            dtype the dtype); the compiled step reads nothing else from it.
        chunk_steps: steps per compiled call (>= 1).
        build: compile the package if it is not there (minutes); False: install it only if it
            exists.
        path: the package file (`aot_package_path` if None).

    Returns:
        The package's path, or None where nothing was installed (no package and ``build``
        False, or a compiler failure, which warns and leaves the arm eager).

    Raises:
        ValueError: an arm without the batch-last step, or a bad ``chunk_steps``.
    """
    if isinstance(chunk_steps, bool) or not isinstance(chunk_steps, int) or chunk_steps < 1:
        raise ValueError(f"chunk_steps must be an integer >= 1, got {chunk_steps!r}")
    if not _batch_last.supports(arm):
        raise ValueError(
            "the ahead-of-time plant needs the batch-last step (the library's RigidTendon or "
            "CompliantTendon, ThelenMuscles, MuscleGeometry and Skeleton)"
        )
    B, dtype = start.q.shape[0], start.q.dtype
    path = Path(path) if path is not None else aot_package_path(arm, B, dtype, chunk_steps)
    fields = (start.q, start.qd, start.activation, start.fiber_length)
    args = tuple(None if x is None else x.detach().T.contiguous() for x in fields)
    module = _Chunk(arm, chunk_steps)
    try:
        if not path.is_file():
            if not build:
                return None
            print(
                f"compiling the plant ahead of time for {B} rows into {path} (once: minutes)",
                file=sys.stderr,
                flush=True,
            )
            use_persistent_cache()
            u = torch.rand(chunk_steps, arm.n_muscles, B, dtype=dtype, device=start.q.device)
            with torch.no_grad():
                program = torch.export.export(module, (*args, u), strict=False)
            path.parent.mkdir(parents=True, exist_ok=True)
            # the packager wants a name ending in .pt2; the rename makes the write atomic
            tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.pt2")
            import torch._inductor as inductor

            inductor.aoti_compile_and_package(program, package_path=str(tmp))
            tmp.replace(path)
        # the C++ loader itself: torch._inductor.aoti_load_package would import Inductor's
        # Python side first (3-4 s), which a package does not need to run
        loader = torch._C._aoti.AOTIModelPackageLoader(str(path), "model", False, 1, -1)
    except Exception as exc:  # noqa: BLE001 - any compiler failure leaves the arm eager
        first = (str(exc).strip().splitlines() or [""])[0][:200]
        warnings.warn(
            f"ahead-of-time compilation failed ({type(exc).__name__}: {first}); running eagerly",
            stacklevel=2,
        )
        return None

    def fast(q, qd, a, l_m, u):
        if q.shape[1] != B or u.shape[0] != chunk_steps or q.dtype != dtype:
            return module.forward(q, qd, a, l_m, u)  # the package runs one shape only
        out = loader.boxed_run([x for x in (q, qd, a, l_m, u) if x is not None])
        return (out[0], out[1], out[2], None if l_m is None else out[3])

    arm._compiled = _Compiled(chunk_steps, "batch-last", fast, module.forward)
    return path
