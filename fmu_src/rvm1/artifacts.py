"""Where the plant FMUs are written and what their files are called (one place for both).

The file stem of a native FMU is also its modelIdentifier, so it is a C identifier.
"""

from __future__ import annotations

import json
import os
import re
from importlib import metadata
from pathlib import Path
from urllib.parse import unquote, urlparse

__all__ = ["FMU_KINDS", "MODEL_NAME", "build_dir", "fmu_filename", "fmu_stem"]

#: modelName of every plant FMU, and the pythonfmu FMU's modelIdentifier (its slave class).
MODEL_NAME = "RVM1Plant"
#: ``python``: pythonfmu FMU (FMI 2.0 only); ``native``: C FMU (FMI 2.0 or 3.0).
FMU_KINDS = ("python", "native")
_FMI_VERSIONS = {"python": (2,), "native": (2, 3)}


def fmu_stem(kind: str, fmi_version: int = 2, set_name: str = "cad") -> str:
    """File stem of a plant FMU: ``RVM1Plant``, ``RVM1Plant_native_fmi3_solid``, ...

    Parameters
    ----------
    kind : {"python", "native"}
        pythonfmu or native C FMU.
    fmi_version : {2, 3}
        FMI version (the pythonfmu FMU is FMI 2.0 only).
    set_name : str
        Parameter set name; ``cad`` (the default set) adds no suffix. For a native FMU
        every non-word character becomes ``_`` (the stem is its modelIdentifier).

    Raises
    ------
    ValueError
        Unknown kind, or an FMI version the kind does not have.
    """
    if kind not in _FMI_VERSIONS:
        raise ValueError(f"FMU kind must be one of {', '.join(FMU_KINDS)}, got {kind!r}")
    if fmi_version not in _FMI_VERSIONS[kind]:
        raise ValueError(f"the {kind} FMU has FMI version(s) "
                         f"{', '.join(map(str, _FMI_VERSIONS[kind]))}, not {fmi_version!r}")
    if kind == "native":
        base, set_name = f"{MODEL_NAME}_native_fmi{fmi_version}", re.sub(r"\W", "_", set_name)
    else:
        base = MODEL_NAME
    return base + ("" if set_name == "cad" else f"_{set_name}")


def fmu_filename(kind: str, fmi_version: int = 2, set_name: str = "cad") -> str:
    """File name of a plant FMU, :func:`fmu_stem` + ``.fmu``."""
    return fmu_stem(kind, fmi_version, set_name) + ".fmu"


def _editable_checkout() -> Path | None:
    """The project folder of an editable install of rvm1 (PEP 610 ``direct_url.json``)."""
    try:
        text = metadata.distribution("rvm1").read_text("direct_url.json")
    except metadata.PackageNotFoundError:
        return None
    if not text:
        return None
    info = json.loads(text)
    url = urlparse(info.get("url", ""))
    if not info.get("dir_info", {}).get("editable") or url.scheme != "file":
        return None
    return Path(unquote(url.path))


def build_dir() -> Path:
    """Folder of the built FMUs.

    ``$RVM1_BUILD_DIR`` if set; else ``build/`` of the checkout rvm1 is installed from in
    editable mode (``pip install -e .``, what ``make venv`` does); else ``build/`` in the
    current working directory (an installed wheel).
    """
    env = os.environ.get("RVM1_BUILD_DIR")
    if env:
        return Path(env)
    checkout = _editable_checkout()
    if checkout is not None and (checkout / "build").is_dir():
        return checkout / "build"
    return Path.cwd() / "build"
