"""Public names of a package imported on first use (PEP 562), for light package imports.

``import sideslip`` or ``import sideslip.export`` must not pull in numba, scipy or torch: the
ONNX runtime runs on numpy and onnxruntime alone, and the registry reads training presets
without torch. A package lists ``{name: module}`` and takes its ``__getattr__``/``__dir__``
from :func:`lazy_exports`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_exports(package: str, exports: Mapping[str, str]
                 ) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for ``package`` whose public ``name`` lives in the module
    ``exports[name]`` (absolute, or relative to ``package``); a looked-up name is cached in the
    package's namespace, so it is imported once."""
    names = sorted(exports)

    def __getattr__(name: str) -> Any:
        try:
            module = exports[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        value = getattr(importlib.import_module(module, package), name)
        setattr(importlib.import_module(package), name, value)
        return value

    def __dir__() -> list[str]:
        return names

    return __getattr__, __dir__
