"""Names of a package that load on first use (PEP 562), so that importing the package stays cheap.

``pop3d``, ``pop3d.io``, ``pop3d.review`` and ``pop3d.video`` export their API this way:
``pop3d --help`` imports small modules of them without pulling in pandas, PyAV or OpenCV,
and a package whose sub-modules import each other in a cycle can still export them all.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

__all__ = ["lazy_exports"]


def lazy_exports(package: str, api: dict[str, str],
                 namespace: dict[str, Any]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The ``__getattr__`` and ``__dir__`` of a package whose names load lazily.

    Parameters
    ----------
    package : str, the package's ``__name__``.
    api : dict, exported name -> module: ``"dataset"`` (a sub-module of ``package``) or a
        dotted absolute module name (``"pop3d.io.dataset"``).
    namespace : dict, the package's ``globals()``: a loaded name is cached there.
    """
    def __getattr__(name: str) -> Any:
        try:
            module = api[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        value = getattr(importlib.import_module(module if "." in module else f"{package}.{module}"), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(api)

    return __getattr__, __dir__
