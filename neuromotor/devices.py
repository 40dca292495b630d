"""Torch devices by name, checked before any work starts.

``resolve_device("cuda")`` returns ``torch.device("cuda")`` when this torch build can use a CUDA
GPU and raises ``ValueError`` naming the device and what is available otherwise, instead of the
``AssertionError`` or ``RuntimeError`` that torch raises deep inside the first rollout. Every
command that runs rollouts (``train``, ``evaluate``, ``generalize``, ``fault-tolerance``,
``exec-floor``, ``sweep``, ``reproduce``) resolves its ``--device`` through it.
"""

from __future__ import annotations

import torch

__all__ = ["available_devices", "resolve_device"]

_ACCELERATORS = ("cuda", "mps", "xpu")


def available_devices() -> list[str]:
    """Device names usable here: ``"cpu"``, then ``"cuda"``, ``"cuda:0"``, ... where present."""
    names = ["cpu"]
    for kind in _ACCELERATORS:
        backend = getattr(torch, kind, None)
        if backend is None or not backend.is_available():
            continue
        names.append(kind)
        count = backend.device_count() if hasattr(backend, "device_count") else 1
        names += [f"{kind}:{i}" for i in range(count)]
    return names


def resolve_device(device: str | torch.device | None, *, name: str = "device") -> torch.device:
    """``device`` as a ``torch.device`` that exists on this machine.

    Args:
        device: ``None`` (the CPU), a ``torch.device`` or a name (``"cpu"``, ``"cuda"``,
            ``"cuda:1"``, ``"mps"``).
        name: how the value is called in error messages (``"--device"`` on the command line).

    Returns:
        the device (``torch.device("cpu")`` for None).

    Raises:
        ValueError: not a device name, a device type this torch build lacks or this machine
            does not have, an index past the last device, or a type rollouts cannot run on
            (``meta``: tensors without data).
    """
    if device is None:
        return torch.device("cpu")
    if isinstance(device, str):
        try:
            dev = torch.device(device.strip())
        except (RuntimeError, ValueError):
            raise ValueError(
                f"{name} must be a torch device such as cpu, cuda or cuda:1, got {device!r}"
            ) from None
    elif isinstance(device, torch.device):
        dev = device
    else:
        raise ValueError(f"{name} must be a device name or torch.device, got {device!r}")
    if dev.type == "cpu":
        return dev
    if dev.type not in _ACCELERATORS:
        raise ValueError(
            f"{name} {str(dev)!r}: rollouts run on cpu, cuda, mps or xpu, not on {dev.type!r}"
        )
    backend = getattr(torch, dev.type, None)
    here = ", ".join(available_devices())
    if backend is None or not backend.is_available():
        raise ValueError(
            f"{name} {str(dev)!r}: no {dev.type} device is available to this torch build "
            f"(torch {torch.__version__}); available here: {here}"
        )
    count = backend.device_count() if hasattr(backend, "device_count") else 1
    if dev.index is not None and dev.index >= count:
        raise ValueError(
            f"{name} {str(dev)!r}: this machine has {count} {dev.type} device(s) "
            f"(indices 0-{count - 1}); available here: {here}"
        )
    return dev
