"""The TOML reader of the standard library (Python >= 3.11) or its backport, tomli."""

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["tomllib"]
