"""Package namespaces that import on first use: ``fv_vision.load_capture`` without paying for
OpenCV, SciPy or IfcOpenShell until a name is used (``fv --help`` stays fast).

Example:
    >>> getattr_, dir_ = lazy_exports("fv_vision", {"hausdorff": "metrics"})
    >>> getattr_("hausdorff").__name__
    'hausdorff'
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping

__all__ = ["lazy_exports"]


def lazy_exports(
    package: str, exports: Mapping[str, str]
) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """The ``__getattr__`` and ``__dir__`` (PEP 562) of ``package`` for ``exports``: public
    name -> the submodule that defines it. A name is imported on first use and then kept in
    the package's namespace."""

    def __getattr__(name: str) -> object:
        if name not in exports:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{exports[name]}"), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted({*vars(sys.modules[package]), *exports})

    return __getattr__, __dir__
