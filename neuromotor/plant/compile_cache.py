"""Where compiled plant steps are kept between processes.

``Arm.compile`` uses TorchInductor, whose on-disk caches (generated code, compiled kernels, the
FX-graph and AOTAutograd caches) live by default in a temporary folder. Pointed at a stable
folder instead, a second process that compiles the same step for the same shape loads the
kernels instead of generating and building them again: seconds instead of a minute or two.

The folder is ``$NEUROMOTOR_CACHE_DIR/inductor`` if that variable is set, else
``$XDG_CACHE_HOME/neuromotor/inductor`` (``~/.cache/neuromotor/inductor`` by default). A
``TORCHINDUCTOR_CACHE_DIR`` set by the user wins over both. Deleting the folder is always safe:
the next compilation is cold again.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["cache_dir", "use_persistent_cache"]

ENV = "NEUROMOTOR_CACHE_DIR"


def cache_dir() -> Path:
    """The folder for Inductor's caches (see the module docstring); not created here."""
    root = os.environ.get(ENV)
    if root:
        return Path(root).expanduser() / "inductor"
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "neuromotor" / "inductor"


def use_persistent_cache() -> str:
    """Point Inductor's caches at :func:`cache_dir` unless the user chose a folder.

    Returns:
        The folder Inductor will use.
    """
    current = os.environ.get("TORCHINDUCTOR_CACHE_DIR")
    if current and current != _torch_default():
        return current  # the user's choice
    path = cache_dir()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:  # read-only home: keep Inductor's temporary folder
        return current or _torch_default()
    os.environ["TORCHINDUCTOR_CACHE_DIR"] = str(path)
    return str(path)


def _torch_default() -> str:
    from torch._inductor.runtime.cache_dir_utils import default_cache_dir

    return os.path.abspath(default_cache_dir())
