"""User controller modules imported from a scenario's folder, without changing ``sys.path``.

A scenario that names ``controller = "myctrl:pd_ff"`` finds ``myctrl.py`` next to itself
(no ``PYTHONPATH``): the file is imported under a unique module name (two scenario
folders may each hold a ``myctrl.py``), with its folder on ``sys.path`` only while it
runs so that it can import its own siblings.
"""

from __future__ import annotations

import hashlib
import importlib.util
import sys
from pathlib import Path

__all__ = ["module_file", "load_file_module"]

#: User controller modules loaded from a file, by absolute path (one module per file).
_FILE_MODULES: dict = {}


def module_file(module_name: str, search_dir) -> Path | None:
    """``search_dir/pkg/mod.py`` (or ``.../mod/__init__.py``) for ``pkg.mod``, if it exists."""
    if search_dir is None:
        return None
    base = Path(search_dir).joinpath(*module_name.split("."))
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate.resolve()
    return None


def load_file_module(path: Path, module_name: str, search_dir):
    """Import the module in ``path`` once; ``search_dir`` is on sys.path only meanwhile."""
    key = str(path)
    if key in _FILE_MODULES:
        return _FILE_MODULES[key]
    digest = hashlib.sha256(key.encode()).hexdigest()[:12]
    unique = f"_rvm1_user_{digest}_{module_name.replace('.', '_')}"
    spec = importlib.util.spec_from_file_location(unique, path)
    module = importlib.util.module_from_spec(spec)
    # Registered under a unique name (two scenario folders may each have a myctrl.py);
    # the folder is on sys.path while the module runs so that it can import its siblings.
    folder = str(Path(search_dir).resolve())
    sys.modules[unique] = module
    sys.path.insert(0, folder)
    try:
        spec.loader.exec_module(module)
    except BaseException:
        sys.modules.pop(unique, None)
        raise
    finally:
        sys.path.remove(folder)
    _FILE_MODULES[key] = module
    return module
