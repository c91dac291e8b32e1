"""The build cache: a library or reference run made once from the same inputs, made again
when any input changes (compiler, parameter values), and kept to its size."""

from __future__ import annotations

import os
import stat
import zipfile

import pytest

from rvm1 import build_cache
from rvm1.native_build import C_SOURCES, build_native_fmu


@pytest.fixture
def counted_cc(tmp_path, monkeypatch):
    """``CC`` set to a wrapper of ``cc`` that appends its arguments to a log at each call."""
    def make(name="cc-counted"):
        log = tmp_path / f"{name}.log"
        wrapper = tmp_path / name
        wrapper.write_text(f'#!/bin/sh\necho "$@" >> "{log}"\nexec cc "$@"\n')
        wrapper.chmod(wrapper.stat().st_mode | stat.S_IXUSR)
        monkeypatch.setenv("CC", str(wrapper))
        return log
    monkeypatch.setenv("RVM1_BUILD_DIR", str(tmp_path / "build"))
    return make


def _calls(log):
    """The compiler's calls, but for the ``--version`` that identifies it: ``(compiled C
    file or "link", ...)`` in order."""
    calls = log.read_text().splitlines() if log.exists() else []
    return [next((w for w in line.split() if w.endswith(".c")), "link")
            for line in calls if line.strip() != "--version"]


def _binary(fmu):
    with zipfile.ZipFile(fmu) as z:
        return next(z.read(n) for n in z.namelist() if n.startswith("binaries/"))


@pytest.mark.slow
def test_a_second_build_from_the_same_inputs_reuses_the_library(counted_cc, tmp_path):
    log = counted_cc()
    first = build_native_fmu("cad", out_dir=tmp_path / "a")
    made = _calls(log)
    assert sorted(made) == sorted([*C_SOURCES[2], "link"])
    second = build_native_fmu("cad", out_dir=tmp_path / "b")
    assert _calls(log) == made
    assert _binary(first) == _binary(second)


@pytest.mark.slow
def test_only_files_whose_source_or_headers_changed_compile_again(counted_cc, tmp_path):
    """Another set changes the generated tables (rvm1_variables.h, fmu_variables.h): the
    files that include them compile again, the dynamics (model.h only) does not, and the
    library is linked again and runs as the other set; another compiler compiles all."""
    log = counted_cc()
    cad = build_native_fmu("cad", out_dir=tmp_path / "a")
    solid = build_native_fmu("solid", out_dir=tmp_path / "b")
    calls = _calls(log)
    assert calls.count("model_dynamics.c") == 1
    assert calls.count("model_params.c") == calls.count("fmi2_glue.c") == calls.count("link") == 2
    assert _binary(cad) != _binary(solid)
    other = counted_cc("cc-other")
    build_native_fmu("cad", out_dir=tmp_path / "c")
    assert sorted(_calls(other)) == sorted([*C_SOURCES[2], "link"])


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


def test_a_failing_compile_names_the_file_and_the_compilers_words_and_stores_nothing(
        tmp_path, monkeypatch):
    from rvm1.native_build import NativeBuildError
    failing = tmp_path / "cc-failing"
    failing.write_text('#!/bin/sh\n[ "$1" = --version ] && exit 0\n'
                       'echo "no room for $*" >&2\nexit 1\n')
    failing.chmod(failing.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setenv("CC", str(failing))
    monkeypatch.setenv("RVM1_BUILD_DIR", str(tmp_path / "build"))
    with pytest.raises(NativeBuildError, match=r"compiling the native FMU failed \(.*-c model") as err:
        build_native_fmu("cad", out_dir=tmp_path / "out")
    assert "no room for" in str(err.value)
    assert not list((tmp_path / "build").rglob("*.o")) and not list((tmp_path / "build").rglob("*.so"))
