"""The build cache: a library or reference run made once from the same inputs, made again
when any input changes (compiler, parameter values), and kept to its size."""

from __future__ import annotations

import os
import stat
import zipfile

import pytest

from rvm1 import build_cache
from rvm1.native_build import build_native_fmu


@pytest.fixture
def counted_cc(tmp_path, monkeypatch):
    """``CC`` set to a wrapper of ``cc`` that appends a line to a log at each call."""
    def make(name="cc-counted"):
        log = tmp_path / f"{name}.log"
        wrapper = tmp_path / name
        wrapper.write_text(f'#!/bin/sh\necho call >> "{log}"\nexec cc "$@"\n')
        wrapper.chmod(wrapper.stat().st_mode | stat.S_IXUSR)
        monkeypatch.setenv("CC", str(wrapper))
        return log
    monkeypatch.setenv("RVM1_BUILD_DIR", str(tmp_path / "build"))
    return make


def _compiles(log):
    # `--version` calls identify the compiler; the rest are compiles
    return sum(1 for _ in log.open()) - 1 if log.exists() else 0


def _binary(fmu):
    with zipfile.ZipFile(fmu) as z:
        return next(z.read(n) for n in z.namelist() if n.startswith("binaries/"))


@pytest.mark.slow
def test_a_second_build_from_the_same_inputs_reuses_the_library(counted_cc, tmp_path):
    log = counted_cc()
    first = build_native_fmu("cad", out_dir=tmp_path / "a")
    assert _compiles(log) == 1
    second = build_native_fmu("cad", out_dir=tmp_path / "b")
    assert _compiles(log) == 1
    assert _binary(first) == _binary(second)


@pytest.mark.slow
def test_other_parameter_values_or_another_compiler_compile_again(counted_cc, tmp_path):
    log = counted_cc()
    build_native_fmu("cad", out_dir=tmp_path / "a")
    build_native_fmu("solid", out_dir=tmp_path / "b")
    assert _compiles(log) == 2
    other = counted_cc("cc-other")
    build_native_fmu("cad", out_dir=tmp_path / "c")
    assert _compiles(other) == 1


def test_a_failed_make_stores_nothing_and_the_cache_keeps_its_newest_entries(
        tmp_path, monkeypatch):
    monkeypatch.setenv("RVM1_BUILD_DIR", str(tmp_path))
    monkeypatch.setattr(build_cache, "KEEP", 2)

    def fail():
        raise RuntimeError("no")
    with pytest.raises(RuntimeError):
        build_cache.cached("x.bin", fail)
    assert not (tmp_path / "cache" / "x.bin").exists()
    for i, name in enumerate(["a.bin", "b.bin", "c.bin"]):
        assert build_cache.cached(name, lambda: name.encode()) == name.encode()
        os.utime(tmp_path / "cache" / name, (1000 + i, 1000 + i))
    assert build_cache.cached("a.bin", lambda: b"made again") == b"made again"
    assert sorted(p.name for p in (tmp_path / "cache").iterdir()) == ["a.bin", "c.bin"]


def test_keys_differ_when_any_part_or_its_boundary_does():
    key = build_cache.key
    assert key("ab", "c") != key("a", "bc")
    assert key("a", b"b") == key(b"a", "b")
    assert key("a") != key("a", "")
