"""A package face whose public names load on first use (PEP 562), so importing the package stays cheap."""
from __future__ import annotations

import importlib
from typing import Any, Callable, Mapping

__all__ = ["lazy_face"]


def lazy_face(package: str, names: Mapping[str, str], module_globals: dict) -> tuple[Callable, Callable]:
    """`__getattr__` and `__dir__` for `package`, resolving each public name from the module `names` gives."""

    def __getattr__(name: str) -> Any:
        if name not in names:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(names[name]), name)

    def __dir__() -> list[str]:
        return sorted(set(module_globals) | set(names))

    return __getattr__, __dir__
