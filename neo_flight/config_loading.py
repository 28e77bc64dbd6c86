"""Typed YAML -> dataclass building: conversion by type hint, range checks from field metadata, every
problem collected with its key path. `neo_flight.config` and the simulator's scenario loader share it.
"""
from __future__ import annotations

import dataclasses
import math
import types as _pytypes
import typing
from typing import Any, Callable, Mapping

__all__ = ["SECTION_VALIDATORS", "_build", "_check_range", "_convert"]

#: Cross-field validators by section class, filled in by `neo_flight.config` (a section's own rules).
SECTION_VALIDATORS: dict[type, Callable[[Any], list[str]]] = {}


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


def _build(cls: type, data: Mapping[str, Any], path: str, problems: list[str]) -> Any:
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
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
