"""The one checked reader of rvm1's TOML files (scenario, sweep and parameter files).

:func:`read_toml` reads a file's bytes and decodes them explicitly: UTF-8, with or without
a byte-order mark (as Windows editors save it); anything else (UTF-16, Latin-1, a binary
file) is refused naming the file. :func:`parse_toml` parses the text. Both raise the
caller's error class with one message format, ``<file>: <what is wrong>``, so every
reader names its files the same way.

The TOML parser is the standard library's (Python >= 3.11) or its backport, tomli.
"""

from __future__ import annotations

import codecs
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["tomllib", "decode_text", "read_toml", "parse_toml"]

#: Byte-order marks of encodings that are not UTF-8, for the message that refuses them.
_OTHER_BOMS = ((codecs.BOM_UTF32_LE, "UTF-32"), (codecs.BOM_UTF32_BE, "UTF-32"),
               (codecs.BOM_UTF16_LE, "UTF-16"), (codecs.BOM_UTF16_BE, "UTF-16"))


def decode_text(data: bytes, source: str, error=ValueError) -> str:
    """``data`` as text: UTF-8 with or without a byte-order mark, else ``error``.

    Parameters
    ----------
    data : bytes
        The file's contents.
    source : str
        The file, as messages name it.
    error : type
        Exception class raised (the caller's: ``ScenarioError``, ``SweepError``,
        ``ParameterError``); called with the message only.
    """
    for bom, name in _OTHER_BOMS:
        if data.startswith(bom):
            raise error(f"{source}: not UTF-8 text (it is {name}); save it as UTF-8")
    if b"\0" in data[:4096]:
        # valid UTF-8 to the decoder, but no TOML file holds NUL: UTF-16 saved without a
        # byte-order mark, or a binary file
        raise error(f"{source}: not UTF-8 text (it holds NUL bytes: UTF-16 without a "
                    "byte-order mark, or a binary file?); save it as UTF-8")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        raise error(f"{source}: not UTF-8 text (byte 0x{data[exc.start]:02x} on line {line}); "
                    "save it as UTF-8") from None


def parse_toml(text: str, source: str, error=ValueError) -> dict:
    """The TOML document ``text`` as a dict; a syntax error raises ``error`` naming ``source``."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{source}: not valid TOML: {exc}") from None


def read_toml(path, error=ValueError, what: str = "file", source: str | None = None) -> dict:
    """Read and parse the TOML file ``path``; every failure raises ``error`` naming it.

    Parameters
    ----------
    path : str, Path or importlib Traversable
        The file.
    error : type
        Exception class raised, called with the message only.
    what : str
        What the file is, for "no such ..." (``"scenario file"``).
    source : str, optional
        How messages name the file (default ``str(path)``).
    """
    source = str(path) if source is None else source
    if isinstance(path, (str, Path)) and not Path(path).is_file():
        raise error(f"{source}: is a folder, expected a {what}" if Path(path).is_dir()
                    else f"{source}: no such {what}")
    try:
        data = path.read_bytes() if hasattr(path, "read_bytes") else Path(path).read_bytes()
    except OSError as exc:
        raise error(f"{source}: cannot be read ({exc.strerror or exc})") from None
    return parse_toml(decode_text(data, source, error), source, error)
