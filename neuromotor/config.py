"""Configuration as data: frozen dataclasses to and from JSON, and ``KEY=VALUE`` overrides.

Every configuration object of the library (``TrainingConfig``, the learners' configs, the
network initializations, the task, the reproduction's settings) is a frozen dataclass that
validates itself on construction. This module turns them into JSON-ready dicts and back
(`encode`, `decode`) and applies command-line overrides (`override`), so that every
hyperparameter of a run can be set without writing Python:

- ``encode(obj)``: nested dicts; a nested configuration object carries its class name under
  ``"type"``, tuples become lists.
- ``decode(cls, data)``: the inverse; a field missing from ``data`` takes its default (so a file
  written before a field existed still loads), an unknown field or type is refused.
- ``override(config, ["learner.lr=1e-3", "task.radius_m=0.1"])``: dotted keys walk nested
  configurations; each value is read as JSON when it parses (``1e-3``, ``true``, ``null``,
  ``[0.8, 1.5]``, ``{"type": "PlainStep", "eta": 0.02}``), else as a plain string, and is then
  checked against the field's annotated type. A field whose type is a choice of configuration
  classes (``learner: NodePerturbationConfig | BPTTConfig``) also takes a class name, which
  stands for that class's ``default()`` (or its bare constructor).

Errors name the key and what is allowed, and come before any work starts: an unknown key, a value
of the wrong type, or a value the dataclass's own validation refuses.
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
from collections.abc import Iterable, Mapping

__all__ = ["CONFIG_TYPES", "register", "encode", "decode", "override", "parse_assignment"]

CONFIG_TYPES: dict[str, type] = {}
"""Configuration classes that may appear (by name, under ``"type"``) in encoded configs."""


def register(cls: type) -> type:
    """Class decorator: make a frozen configuration dataclass known to `decode` and `override`."""
    if not (dataclasses.is_dataclass(cls) and isinstance(cls, type)):
        raise TypeError(f"{cls!r} is not a dataclass")
    CONFIG_TYPES[cls.__name__] = cls
    return cls


# ---------------------------------------------------------------------------- JSON
def encode(obj):
    """JSON-ready form of a configuration object (nested dataclasses carry ``"type"``)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out = {"type": type(obj).__name__}
        for f in dataclasses.fields(obj):
            if f.metadata.get("config", True):
                out[f.name] = encode(getattr(obj, f.name))
        return out
    if isinstance(obj, tuple | list):
        return [encode(v) for v in obj]
    return obj


def decode(cls: type, data: Mapping, key: str = ""):
    """Build ``cls`` from its `encode`d form; raises ValueError naming the offending key.

    Fields missing from ``data`` take their defaults; an unknown field, a ``"type"`` that is not
    ``cls`` (or a registered subclass choice of the field) or a value of the wrong type is
    refused.
    """
    if not isinstance(data, Mapping):
        raise ValueError(f"{_where(key)}expected a {cls.__name__} object, got {_show(data)}")
    data = dict(data)
    name = data.pop("type", cls.__name__)
    if name != cls.__name__:
        raise ValueError(f"{_where(key)}expected type {cls.__name__!r}, got {name!r}")
    hints = _hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.metadata.get("config", True)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ValueError(
            f"{_where(key)}unknown {cls.__name__} field(s) {unknown}; allowed are {sorted(fields)}"
        )
    values = {
        k: _coerce(v, hints[k], _join(key, k), current=None, from_text=False)
        for k, v in data.items()
    }
    return _construct(cls, values, key)


# ---------------------------------------------------------------------------- overrides
def parse_assignment(text: str) -> tuple[str, str]:
    """``"a.b=value"`` -> ``("a.b", "value")``; ValueError if there is no ``=`` or no key."""
    if not isinstance(text, str):
        raise ValueError(f"an override must be a string KEY=VALUE, got {text!r}")
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ValueError(
            f"an override must look like KEY=VALUE (e.g. learner.lr=1e-3), got {text!r}"
        )
    return key, value.strip()


def override(config, assignments: Iterable[str] | Mapping[str, object]):
    """A copy of ``config`` with dotted-key assignments applied in order.

    Args:
        config: a frozen configuration dataclass (e.g. ``TrainingConfig``).
        assignments: ``["KEY=VALUE", ...]`` strings (values parsed as JSON when they parse,
            else taken as strings) or a mapping ``{key: value}`` of Python values.

    Returns:
        the new configuration (validated by its own constructor).

    Raises:
        ValueError: an unknown key, a value of the wrong type, or one the configuration refuses;
            the message names the key and what is allowed.
    """
    if isinstance(assignments, Mapping):
        items = [(k, v, False) for k, v in assignments.items()]
    else:
        items = [(*parse_assignment(a), True) for a in assignments]
    for key, value, from_text in items:
        config = _set(config, key.split("."), value, from_text, key)
    return config


def _set(obj, path: list[str], value, from_text: bool, full: str):
    if not (dataclasses.is_dataclass(obj) and not isinstance(obj, type)):
        done = full[: len(full) - len(".".join(path))].rstrip(".")
        raise ValueError(
            f"unknown key {full!r}: {done!r} is {_show(obj)}, which has no fields to set"
        )
    cls = type(obj)
    fields = {f.name for f in dataclasses.fields(obj) if f.metadata.get("config", True)}
    name = path[0]
    if name not in fields:
        prefix = full[: len(full) - len(".".join(path))]
        raise ValueError(
            f"unknown key {full!r}: {cls.__name__} has no field {name!r}; allowed are "
            + ", ".join(prefix + f for f in sorted(fields))
        )
    current = getattr(obj, name)
    key = full[: len(full) - len(".".join(path))] + name
    if len(path) == 1:
        new = _coerce(_parse(value) if from_text else value, _hints(cls)[name], key, current,
                      from_text)  # fmt: skip
    else:
        new = _set(current, path[1:], value, from_text, full)
    return _replace(obj, key, **{name: new})


def _parse(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        low = text.lower()
        if low in ("none", "null"):
            return None
        if low in ("true", "false"):
            return low == "true"
        return text


# ---------------------------------------------------------------------------- coercion
def _coerce(value, tp, key: str, current, from_text: bool):
    """``value`` as an instance of the annotated type ``tp``, or ValueError naming ``key``."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        members = typing.get_args(tp)
        if value is None:
            if type(None) in members:
                return None
            raise ValueError(f"{key}: None is not allowed; expected {_type_name(tp)}")
        choices = [m for m in members if dataclasses.is_dataclass(m)]
        if choices and (isinstance(value, str) or isinstance(value, Mapping)):
            return _dataclass_choice(value, choices, key, current)
        others = [m for m in members if m is not type(None)]
        if len(others) == 1:  # Optional[X]: X's own message is the precise one
            return _coerce(value, others[0], key, current, from_text)
        for m in others:
            try:
                return _coerce(value, m, key, current, from_text)
            except ValueError:
                pass
        raise ValueError(f"{key}: expected {_type_name(tp)}, got {_show(value)}")
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        return _dataclass_choice(value, [tp], key, current)
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ValueError(f"{key}: expected true or false, got {_show(value)}")
    if tp is int:
        if isinstance(value, bool):
            raise ValueError(f"{key}: expected an integer, got {_show(value)}")
        if isinstance(value, int):
            return value
        if isinstance(value, float) and math.isfinite(value) and value == int(value):
            return int(value)  # 2e4 from a command line
        raise ValueError(f"{key}: expected an integer, got {_show(value)}")
    if tp is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        raise ValueError(f"{key}: expected a number, got {_show(value)}")
    if tp is str:
        if isinstance(value, str):
            return value
        raise ValueError(f"{key}: expected a string, got {_show(value)}")
    if origin is tuple:
        args = typing.get_args(tp)
        if isinstance(value, str):
            value = [_parse(v.strip()) for v in value.split(",") if v.strip()]
        if not isinstance(value, list | tuple):
            raise ValueError(f"{key}: expected a list ({_type_name(tp)}), got {_show(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(
                _coerce(v, args[0], f"{key}[{i}]", None, False) for i, v in enumerate(value)
            )
        if len(value) != len(args):
            raise ValueError(
                f"{key}: expected {len(args)} values ({_type_name(tp)}), got {len(value)}"
            )
        return tuple(
            _coerce(v, a, f"{key}[{i}]", None, False)
            for i, (v, a) in enumerate(zip(value, args, strict=True))
        )
    if tp is typing.Any or tp is object:
        return value
    raise ValueError(f"{key}: cannot set a value of type {_type_name(tp)}")


def _dataclass_choice(value, choices: list[type], key: str, current):
    names = {c.__name__: c for c in choices}
    if isinstance(value, str):
        if value not in names:
            raise ValueError(f"{key}: expected one of {sorted(names)}, got {value!r}")
        cls = names[value]
        default = getattr(cls, "default", None)
        return default() if callable(default) else _construct(cls, {}, key)
    if isinstance(value, Mapping):
        data = dict(value)
        name = data.get("type")
        if name is None:
            # fields of the current object (or of the only choice) replaced
            if current is not None and type(current) in choices:
                return override(current, {**data}) if data else current
            if len(choices) == 1:
                return decode(choices[0], data, key)
            raise ValueError(f'{key}: name the type among {sorted(names)} with a "type" entry')
        if name not in names:
            raise ValueError(f"{key}: expected a type among {sorted(names)}, got {name!r}")
        return decode(names[name], data, key)
    raise ValueError(f"{key}: expected one of {sorted(names)} or an object, got {_show(value)}")


def _construct(cls: type, values: dict, key: str):
    try:
        return cls(**values)
    except ValueError as exc:
        raise ValueError(f"{_where(key)}{exc}") from None
    except TypeError as exc:
        raise ValueError(f"{_where(key)}bad {cls.__name__} fields: {exc}") from None


def _replace(obj, key: str, **changes):
    try:
        return dataclasses.replace(obj, **changes)
    except ValueError as exc:
        raise ValueError(f"{key}: {exc}") from None


_HINTS: dict[type, dict] = {}


def _hints(cls: type) -> dict:
    if cls not in _HINTS:
        import sys

        module = sys.modules.get(cls.__module__)
        ns = {**CONFIG_TYPES, **(vars(module) if module else {})}
        _HINTS[cls] = typing.get_type_hints(cls, globalns=ns)
    return _HINTS[cls]


def _type_name(tp) -> str:
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if tp is type(None):
        return "null"
    if typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_type_name(args[0])}"
        return "[" + ", ".join(_type_name(a) for a in args) + "]"
    return {bool: "true/false", int: "an integer", float: "a number", str: "a string"}.get(
        tp, getattr(tp, "__name__", str(tp))
    )


def _show(value) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _join(key: str, name: str) -> str:
    return f"{key}.{name}" if key else name


def _where(key: str) -> str:
    return f"{key}: " if key else ""
