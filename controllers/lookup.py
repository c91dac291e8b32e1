"""Factory lookup: a shipped factory or ``module:function``, called and checked.

A scenario names a shipped factory (:data:`rvm1.controllers.library.FACTORIES`) or
``module:function``, the module a file next to the scenario file or an installed one
(:func:`resolve_factory`); :func:`make_controller` calls it with the factory contract of
:mod:`rvm1.controllers.library` and :func:`check_system` checks the system it returns.
"""

from __future__ import annotations

import importlib
import inspect

import control as ct

from rvm1.parameters import Robot

from .library import FACTORIES, ControllerError
from .signals import SIGNALS, TAU
from .user_modules import load_file_module, module_file

__all__ = ["resolve_factory", "accepts", "make_controller", "check_system"]


def resolve_factory(name: str, search_dir=None):
    """A shipped factory by name, or ``module:function``.

    ``module`` is looked up first as a file in ``search_dir`` (the scenario file's
    folder: ``myctrl`` is ``search_dir/myctrl.py``, ``pkg.mod`` is
    ``search_dir/pkg/mod.py``), then on ``sys.path``; ``sys.path`` is left as it was.
    """
    if name in FACTORIES:
        return FACTORIES[name]
    if not isinstance(name, str) or ":" not in name:
        raise ControllerError(f"unknown controller {name!r}: expected one of "
                              f"{', '.join(FACTORIES)} or 'module:factory' (a module file next "
                              "to the scenario file, or an installed package)")
    module_name, _, attr = name.partition(":")
    path = module_file(module_name, search_dir)
    try:
        module = (load_file_module(path, module_name, search_dir) if path is not None
                  else importlib.import_module(module_name))
    except ImportError as exc:
        where = "" if search_dir is None else \
            f" (not found as a file in {search_dir} either)"
        raise ControllerError(f"controller {name!r}: cannot import {module_name!r}{where}: "
                              f"{exc}") from None
    except Exception as exc:  # noqa: BLE001 - a user's module may raise anything on import
        raise ControllerError(f"controller {name!r}: importing {path or module_name} failed: "
                              f"{type(exc).__name__}: {exc}") from None
    factory = getattr(module, attr, None)
    if not callable(factory):
        raise ControllerError(f"controller {name!r}: {module_name} has no callable {attr!r}")
    return factory


def accepts(factory, keyword: str) -> bool:
    """Whether ``factory`` takes the keyword argument ``keyword``."""
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):
        return False
    return keyword in sig.parameters or any(
        p.kind is inspect.Parameter.VAR_KEYWORD for p in sig.parameters.values())


def _names_keyword(factory, keyword: str) -> bool:
    """Whether ``factory`` names ``keyword`` itself (a ``**kwargs`` catch-all does not count)."""
    try:
        return keyword in inspect.signature(factory).parameters
    except (TypeError, ValueError):
        return False


def make_controller(name: str, model: Robot, params: dict | None = None,
                    gravity_input: bool = False, dt: float | None = None, search_dir=None):
    """Build and check the controller ``name`` for ``model`` with keyword ``params``.

    The factory contract: ``factory(model=robot, **params)``, plus ``dt=step`` [s] when
    the factory has a ``dt`` parameter (a discrete controller then samples at the
    communication step) and ``params`` does not give it. ``gravity_input=True`` asks a
    factory that has a ``gravity`` keyword (and was not given one in ``params``) for
    ``gravity="input"``, i.e. to read the plant's ``G[i]``. ``search_dir``: where the
    module of a ``module:factory`` is looked for first (:func:`resolve_factory`).

    Raises
    ------
    ControllerError
        Unknown factory or parameter, or a system that does not fit the interface.
    """
    factory = resolve_factory(name, search_dir)
    kwargs = dict(params or {})
    if gravity_input and "gravity" not in kwargs and accepts(factory, "gravity"):
        kwargs["gravity"] = "input"
    if dt is not None and "dt" not in kwargs and _names_keyword(factory, "dt"):
        kwargs["dt"] = dt
    try:
        sig = inspect.signature(factory)
        sig.bind(model=model, **kwargs)
    except TypeError as exc:
        allowed = [p for p in inspect.signature(factory).parameters if p not in ("model", "name")]
        raise ControllerError(f"controller {name!r}: {exc} (parameters: {', '.join(allowed)})") from None
    except ValueError:
        pass
    try:
        system = factory(model=model, **kwargs)
    except ControllerError as exc:
        raise ControllerError(f"controller {name!r}: {exc}") from None
    except Exception as exc:  # noqa: BLE001 - a user's factory may raise anything
        raise ControllerError(f"controller {name!r}: the factory failed: "
                              f"{type(exc).__name__}: {exc}") from None
    check_system(system, name)
    return system


def check_system(system, name: str = "controller") -> None:
    """Raise :class:`ControllerError` unless ``system`` fits the controller interface."""
    if not isinstance(system, (ct.NonlinearIOSystem, ct.StateSpace)):
        raise ControllerError(f"controller {name!r}: factory returned {type(system).__name__}, "
                              "expected a python-control nlsys or ss")
    allowed = {s for names in SIGNALS.values() for s in names}
    inputs = list(system.input_labels)
    unknown = [s for s in inputs if s not in allowed]
    if unknown:
        raise ControllerError(
            f"controller {name!r}: unknown input signal(s) {unknown}; inputs must be named "
            "q_ref[i], qd_ref[i], q[i], qd[i] (optionally qdd_ref[i], G[i]), i = 1..5")
    if len(set(inputs)) != len(inputs):
        raise ControllerError(f"controller {name!r}: duplicate input names {inputs}")
    outputs = list(system.output_labels)
    if sorted(outputs) != sorted(TAU):
        raise ControllerError(f"controller {name!r}: outputs must be exactly {TAU}, got {outputs}")
