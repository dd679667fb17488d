"""Lazy re-exports (PEP 562): a package names its public objects by submodule and imports a submodule on
the first use of one of its names, so that importing the package (and `cdpr-jax --help`) does not import
JAX."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, Sequence


def exports(package: str, names: Mapping[str, Sequence[str]], submodules: Sequence[str] = ()
            ) -> tuple[Callable[[str], object], Callable[[], list[str]], list[str]]:
    """`(__getattr__, __dir__, __all__)` for `package`: `names` maps a submodule (relative to `package`)
    to the public names it defines; `submodules` are importable as attributes."""
    where = {name: mod for mod, ns in names.items() for name in ns}
    public = sorted(where)
    space = vars(importlib.import_module(package))

    def __getattr__(name: str):
        if name in where:
            value = getattr(importlib.import_module(f".{where[name]}", package), name)
            space[name] = value
            return value
        if name in submodules:
            return importlib.import_module(f".{name}", package)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__() -> list[str]:
        return sorted({k for k in space if not k.startswith("_")} | set(public) | set(submodules))

    return __getattr__, __dir__, public
