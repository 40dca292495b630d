"""Per-dtype casts of a plant module's float64 buffers, kept between calls of the eager step.

The plant's modules store their constants as float64 buffers and compute in the dtype of their
input. Casting a dozen buffers at every step costs more than the arithmetic of a small batch, so
the casts (and constants derived from them) are cached per module, dtype and device. The key also
holds the identity and version counter of every buffer, so an in-place change of a buffer, or a
new buffer assigned in its place, rebuilds the cache. Under ``torch.compile`` nothing is cached:
the casts become part of the graph, where Inductor folds them.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn

_MAX_ENTRIES = 8


def per_dtype(module: nn.Module, like: torch.Tensor, build: Callable[[], object], tag=None):
    """``build()`` for ``like``'s dtype and device, cached on ``module`` while its buffers stay.

    Args:
        module: the module whose (direct) buffers ``build`` reads.
        like: a tensor of the dtype and device wanted.
        build: makes the constants (no arguments).
        tag: anything hashable that also selects the entry (e.g. the layout).

    Returns:
        What ``build`` returned, from the cache when the dtype, device and buffers are unchanged.
    """
    if torch.compiler.is_compiling():
        return build()
    key = (
        tag,
        like.dtype,
        like.device,
        tuple((id(b), b._version) for b in module._buffers.values() if b is not None),
    )
    cache = module.__dict__.setdefault("_per_dtype", {})
    hit = cache.get(key)
    if hit is None:
        if len(cache) >= _MAX_ENTRIES:
            cache.clear()
        hit = cache[key] = build()
    return hit
