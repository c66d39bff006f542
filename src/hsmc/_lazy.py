"""Lazy package attributes (PEP 562): a package's public names are imported on first use.

``hsmc --help`` and ``hsmc validate`` then import only what they need (typer, pydantic,
the config schema), not numba, scipy and the compiled engine; ``import hsmc;
hsmc.Scenario`` and ``from hsmc import Scenario`` work as before.

``attach(globals(), {"Name": ".module", ...})`` returns the package's ``__getattr__`` and
``__dir__``: ``Name`` is ``getattr(import_module(".module", package), "Name")``, cached in
the package's namespace after the first access; a name mapped to itself
(``{"testing": ".testing"}``) is the submodule.
"""

from __future__ import annotations

import importlib


def attach(namespace: dict, table: dict):
    package = namespace["__name__"]

    def __getattr__(name):
        where = table.get(name)
        if where is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        module = importlib.import_module(where, package)
        value = module if where.lstrip(".") == name else getattr(module, name)
        namespace[name] = value
        return value

    def __dir__():
        return sorted(set(namespace) | set(table))

    return __getattr__, __dir__
