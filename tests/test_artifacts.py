"""Built FMUs are reused only while they match the installed sources."""

import pytest

from rvm1 import artifacts
from rvm1.scenarios.plants import fmu_path


def test_fmu_from_other_sources_is_not_current(tmp_path):
    fmu = tmp_path / "RVM1Plant_native_fmi2.fmu"
    assert not artifacts.is_current(fmu)                  # missing
    fmu.write_bytes(b"PK")
    assert not artifacts.is_current(fmu)                  # no record of its sources
    artifacts.mark_current(fmu)
    assert artifacts.is_current(fmu)
    (tmp_path / (fmu.name + ".sources")).write_text("0123456789abcdef\n")
    assert not artifacts.is_current(fmu)                  # built from other sources


@pytest.mark.slow
def test_fmu_path_rebuilds_a_stale_fmu_and_reuses_a_current_one(tmp_path, monkeypatch):
    monkeypatch.setenv("RVM1_BUILD_DIR", str(tmp_path))
    built = fmu_path("native")
    assert built.parent == tmp_path and artifacts.is_current(built)
    first = built.stat().st_mtime_ns
    assert fmu_path("native").stat().st_mtime_ns == first          # current: reused
    (tmp_path / (built.name + ".sources")).write_text("0123456789abcdef\n")
    rebuilt = fmu_path("native")
    assert rebuilt.stat().st_mtime_ns != first and artifacts.is_current(rebuilt)
