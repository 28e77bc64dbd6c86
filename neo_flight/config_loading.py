"""Typed YAML -> dataclass building: conversion by type hint, range checks from field metadata, every
problem collected with its key path. `neo_flight.config` and the simulator's scenario loader share it.
"""
from __future__ import annotations

import dataclasses
import logging
import math
import types as _pytypes
import typing
import warnings
from typing import Any, Callable, Mapping

from neo_flight.errors import ConfigError

__all__ = ["SECTION_VALIDATORS", "RENAMED_KEYS", "section_problems", "checked_section", "_build", "_check_range", "_convert"]

log = logging.getLogger(__name__)

#: Cross-field validators by section class, filled in by `neo_flight.config` (a section's own rules).
SECTION_VALIDATORS: dict[type, Callable[[Any], list[str]]] = {}
#: Deprecated key -> its new name, by section class (filled in by `neo_flight.config`): the old key still
#: loads, with a DeprecationWarning and a log line naming the new one.
RENAMED_KEYS: dict[type, dict[str, str]] = {}


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, _pytypes.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if origin is not None:
        args = ", ".join(_type_name(a) for a in typing.get_args(tp))
        return f"{origin.__name__}[{args}]"
    if tp is type(None):
        return "null"
    return getattr(tp, "__name__", str(tp))


def _convert(value: Any, tp: Any, path: str, problems: list[str]) -> Any:
    """Convert a YAML value to `tp`, appending a problem (and returning None) when it does not fit."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, _pytypes.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        for a in args:
            if a is type(None):
                continue
            sub: list[str] = []
            out = _convert(value, a, path, sub)
            if not sub:
                return out
        problems.append(f"{path}: got {value!r}, expected {_type_name(tp)}")
        return None
    if dataclasses.is_dataclass(tp):
        if value is None:
            value = {}
        if not isinstance(value, Mapping):
            problems.append(f"{path}: got {value!r}, expected a mapping of {tp.__name__} keys")
            return None
        return _build(tp, value, path, problems)
    if origin is list:
        (item_tp,) = typing.get_args(tp) or (Any,)
        if not isinstance(value, list):
            problems.append(f"{path}: got {value!r}, expected a list of {_type_name(item_tp)}")
            return None
        return [_convert(v, item_tp, f"{path}[{i}]", problems) for i, v in enumerate(value)]
    if origin is dict:
        k_tp, v_tp = typing.get_args(tp) or (Any, Any)
        if not isinstance(value, Mapping):
            problems.append(f"{path}: got {value!r}, expected a mapping")
            return None
        return {str(k): _convert(v, v_tp, f"{path}.{k}", problems) for k, v in value.items()}
    if tp is Any:
        return value
    if tp is bool:
        if isinstance(value, bool):
            return value
        problems.append(f"{path}: got {value!r}, expected true or false")
        return None
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        problems.append(f"{path}: got {value!r}, expected an integer")
        return None
    if tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            v = float(value)
            if not math.isfinite(v):
                problems.append(f"{path}: got {value!r}, expected a finite number")
                return None
            return v
        problems.append(f"{path}: got {value!r}, expected a number")
        return None
    if tp is str:
        if isinstance(value, str):
            return value
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return str(value)  # camera source 0 -> "0"
        problems.append(f"{path}: got {value!r}, expected a string")
        return None
    problems.append(f"{path}: unsupported config type {tp!r}")
    return None


def _check_range(value: Any, meta: Mapping[str, Any], path: str, problems: list[str]) -> None:
    if value is None or not meta:
        return
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        problems.append(f"{path}: got {value!r}, expected one of {', '.join(map(str, choices))}")
        return
    lo, hi = meta.get("lo"), meta.get("hi")
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if lo is not None and (value < lo or (meta.get("lo_open") and value == lo)):
            rel = ">" if meta.get("lo_open") else ">="
            problems.append(f"{path}: got {value!r}, expected {rel} {lo}" + (f" ({meta['doc']})" if meta.get("doc") else ""))
        if hi is not None and (value > hi or (meta.get("hi_open") and value == hi)):
            rel = "<" if meta.get("hi_open") else "<="
            problems.append(f"{path}: got {value!r}, expected {rel} {hi}" + (f" ({meta['doc']})" if meta.get("doc") else ""))


def section_problems(obj: Any, path: str = "") -> list[str]:
    """Every problem of a section object built in code: finite numbers, field ranges and choices (the `F`
    metadata), nested sections, then the section's cross-field validator. The one check behind `load_config`'s
    ranges and the `from_config`/keyword constructors of drivers, controllers and safety parts."""
    problems: list[str] = []
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        where = f"{path}.{f.name}" if path else f.name
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            problems += section_problems(value, where)
        elif isinstance(value, float) and not math.isfinite(value):
            problems.append(f"{where}: got {value!r}, expected a finite number")
        else:
            _check_range(value, f.metadata, where, problems)
    validator = SECTION_VALIDATORS.get(type(obj))
    if validator is not None and not problems:  # cross-field rules assume each field is in range
        problems.extend(f"{path}: {p}" if path else p for p in validator(obj))
    return problems


def checked_section(obj: Any, path: str) -> Any:
    """`obj` itself when `section_problems` finds nothing; else ConfigError listing every problem (for parts
    built from a section made in code, which no YAML loader checked)."""
    problems = section_problems(obj, path)
    if problems:
        raise ConfigError(problems, path)
    return obj


def _renamed(cls: type, data: Mapping[str, Any], path: str) -> Mapping[str, Any]:
    """`data` with deprecated keys of `cls` moved to their new names (warns once per key and load)."""
    renames = RENAMED_KEYS.get(cls, {})
    if not any(old in data for old in renames):
        return data
    out = dict(data)
    for old, new in renames.items():
        if old not in out:
            continue
        where = f"{path}.{old}" if path else old
        msg = f"config key {where} is deprecated: write {new} (same value)"
        warnings.warn(msg, DeprecationWarning, stacklevel=2)
        log.warning("%s", msg)
        value = out.pop(old)
        out.setdefault(new, value)  # both given: the new name wins
    return out


def _build(cls: type, data: Mapping[str, Any], path: str, problems: list[str]) -> Any:
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    data = _renamed(cls, data, path)
    for key in data:
        if key not in fields:
            where = f"{path}.{key}" if path else str(key)
            problems.append(f"{where}: unknown key (known keys: {', '.join(sorted(fields))})")
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        if name not in data:
            continue
        where = f"{path}.{name}" if path else name
        before = len(problems)
        value = _convert(data[name], hints[name], where, problems)
        if len(problems) == before:
            _check_range(value, f.metadata, where, problems)
            kwargs[name] = value
    try:
        obj = cls(**kwargs)
    except (TypeError, ValueError) as exc:  # pragma: no cover - defaults are valid
        problems.append(f"{path or cls.__name__}: {exc}")
        return None
    validator = SECTION_VALIDATORS.get(cls)
    if validator is not None:
        problems.extend(f"{path}: {p}" if path else p for p in validator(obj))
    return obj
