"""Packages whose exported names load on first use (PEP 562 module ``__getattr__``): a
command that needs one light module does not import every heavy one with the package."""

from __future__ import annotations

import importlib
import importlib.util
import sys

__all__ = ["exports"]


def exports(package: str, where: dict, submodules: bool = False):
    """``(__getattr__, __dir__)`` for ``package``, whose name ``n`` is
    ``where[n]``'s attribute ``n`` (a module name, absolute or relative to the package); with
    ``submodules``, any other public name that is a submodule loads as that module."""
    def __getattr__(name):
        if name in where:
            module = where[name]
            value = getattr(importlib.import_module(module if "." in module and
                                                    not module.startswith(".") else
                                                    f"{package}.{module.lstrip('.')}"), name)
        elif submodules and not name.startswith("_") and importlib.util.find_spec(f"{package}.{name}"):
            value = importlib.import_module(f"{package}.{name}")
        else:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        setattr(sys.modules[package], name, value)
        return value

    def __dir__():
        return sorted(set(vars(sys.modules[package])) | set(where))

    return __getattr__, __dir__
