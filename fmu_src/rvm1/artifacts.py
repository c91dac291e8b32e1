"""Where the plant FMUs are written and what their files are called (one place for both).

The file stem of a native FMU is also its modelIdentifier, so it is a C identifier.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from importlib import metadata, resources
from pathlib import Path
from urllib.parse import unquote, urlparse

__all__ = ["FMU_KINDS", "MODEL_NAME", "build_dir", "fmu_filename", "fmu_stem", "sources_digest",
           "is_current", "mark_current"]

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


#: Packages an FMU is built from: the model package (the pythonfmu FMU carries a copy, the
#: native builder writes the header and modelDescription from it), the C sources, the slave.
_SOURCE_PACKAGES = ("rvm1", "rvm1.native_c", "rvm1.slave")
_SOURCE_SUFFIXES = (".py", ".c", ".h", ".toml")


def _source_files(folder):
    for item in sorted(folder.iterdir(), key=lambda i: i.name):
        if item.is_dir() and item.name != "__pycache__":
            yield from _source_files(item)
        elif item.is_file() and item.name.endswith(_SOURCE_SUFFIXES):
            yield item


def sources_digest() -> str:
    """Digest of every source a plant FMU is built from (Python, C, parameter sets)."""
    h = hashlib.sha256()
    for package in _SOURCE_PACKAGES:
        for item in _source_files(resources.files(package)):
            h.update(item.name.encode() + b"\0" + item.read_bytes())
    return h.hexdigest()[:16]


def _stamp(fmu) -> Path:
    fmu = Path(fmu)
    return fmu.with_name(fmu.name + ".sources")


def is_current(fmu, digest: str | None = None) -> bool:
    """Whether ``fmu`` exists and was built from the installed sources (:func:`mark_current`
    wrote their digest beside it): an FMU left from older sources is not. ``digest``: a
    :func:`sources_digest` already computed (it reads every source file)."""
    try:
        return (Path(fmu).is_file()
                and _stamp(fmu).read_text().strip() == (digest or sources_digest()))
    except OSError:
        return False


def mark_current(fmu, digest: str | None = None) -> Path:
    """Record beside a freshly built ``fmu`` that it is built from the installed sources
    (``digest`` as for :func:`is_current`)."""
    stamp = _stamp(fmu)
    stamp.write_text((digest or sources_digest()) + "\n")
    return stamp
