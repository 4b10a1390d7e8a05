"""Lazy attributes for package ``__init__`` modules (PEP 562 module ``__getattr__``).

A package that re-exports names from heavy submodules (scipy, h5py, matplotlib,
pandas behind them) lists them here instead of importing them, so that
``import ehd_pipeline`` and ``ehd --help`` stay fast; the submodule is imported
on first access of one of its names and the value is then cached in the
package namespace. ``from package import name`` works unchanged.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping


def lazy_exports(
    package: str, namespace: dict, names: Mapping[str, str]
) -> tuple[Callable[[str], object], Callable[[], list]]:
    """Build ``__getattr__`` and ``__dir__`` for a package with lazily imported names.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    namespace : dict
        The package's ``globals()``; a resolved name is stored there so that
        ``__getattr__`` runs at most once per name.
    names : mapping of str to str
        Exported name -> submodule it lives in, relative to ``package``
        (e.g. ``{"solve": ".core"}``); a name mapped to itself (``{"io": ".io"}``)
        is the submodule.

    Returns
    -------
    (__getattr__, __dir__)
        To be bound at module level of the package.
    """

    def __getattr__(name: str):
        try:
            module = names[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        value = importlib.import_module(module, package)
        if value.__name__ != f"{package}.{name}":
            value = getattr(value, name)
        namespace[name] = value
        return value

    def __dir__() -> list:
        return sorted(set(namespace) | set(names))

    return __getattr__, __dir__
