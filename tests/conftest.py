"""Shared fixtures: the shipped parameter sets, random states and the plant FMUs (each
built once per test session)."""

import numpy as np
import pytest

import rvm1

SETS = ("cad", "solid")


@pytest.fixture(scope="session", params=SETS)
def robot(request):
    """Each shipped parameter set in turn."""
    return rvm1.load(request.param)


@pytest.fixture(scope="session")
def plant_fmus(tmp_path_factory):
    """``plant_fmus(kind="native", params="cad", fmi_version=2)``: the path of that plant
    FMU, built once per session (tests treat it as read-only: unpack or copy to change it)."""
    built = {}

    def get(kind: str = "native", params: str = "cad", fmi_version: int = 2):
        key = (kind, params, fmi_version)
        if key not in built:
            out = tmp_path_factory.mktemp(f"plant_{kind}_{params}_fmi{fmi_version}")
            if kind == "native":
                from rvm1.native_build import build_native_fmu
                built[key] = build_native_fmu(params=params, out_dir=out, fmi_version=fmi_version)
            elif kind == "python" and fmi_version == 2:
                from rvm1.fmu_build import build_python_fmu
                built[key] = build_python_fmu(params=params, out_dir=out)
            else:
                raise ValueError(f"plant_fmus: no {kind} FMU for FMI {fmi_version}")
        return built[key]
    return get


@pytest.fixture
def rng():
    return np.random.default_rng(20161216)
