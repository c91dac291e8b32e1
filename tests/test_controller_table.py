"""One table of the controllers with a C form (rvm1.controllers.c_forms): the C header is
generated from it, and a kind outside it is refused with its name everywhere."""

import ctypes

import numpy as np
import pytest

from rvm1 import load
from rvm1.controllers import pd_gravity
from rvm1.controllers.c_forms import C_FORMS, C_LAWS, HEADER_NAME, c_header
from rvm1.native import library
from rvm1.native_build import c_source_dir
from rvm1.scenarios import RunSpec, run
from rvm1.scenarios.exports.components import ExportError, controller_law
from rvm1.controllers import Sampled


def test_the_c_header_is_the_one_the_table_generates():
    committed = (c_source_dir() / HEADER_NAME).read_text()
    assert committed == c_header(), ("fmu_src/c/rvm1_controllers.h is stale: run "
                                     "python -m rvm1.controllers.c_forms")


def test_every_shipped_factory_with_a_twin_is_in_the_table():
    import rvm1.controllers.library as lib
    marked = set()
    robot = load("cad")
    for name in ("pd_gravity", "pid_gravity", "computed_torque", "lqr"):
        marked.add(getattr(lib, name)(robot).native_twin["kind"])
    assert marked == set(C_FORMS)


def _bogus(tmp_path, monkeypatch):
    (tmp_path / "bogus_ctrl.py").write_text(
        "from rvm1.controllers import pd_gravity\n"
        "def bogus(model):\n"
        "    pd = pd_gravity(model)\n"
        "    pd.native_twin = dict(pd.native_twin, kind='bogus_law')\n"
        "    return pd\n")
    monkeypatch.syspath_prepend(str(tmp_path))


def test_a_kind_without_a_c_form_is_refused_by_the_runner_naming_it(tmp_path, monkeypatch):
    _bogus(tmp_path, monkeypatch)
    result = run(RunSpec(duration=0.002, controller="bogus_ctrl:bogus"))
    assert result.status == "error"
    assert "bogus_law" in result.message and "no C form" in result.message


def test_a_kind_without_a_c_form_is_refused_by_the_export_naming_it():
    system = pd_gravity(load("cad"))
    system.native_twin = dict(system.native_twin, kind="bogus_law")
    with pytest.raises(ExportError, match="bogus_law"):
        controller_law(Sampled(system, 1e-4))


def test_the_c_setter_refuses_an_unknown_law_and_a_gain_vector_of_another_size():
    lib = library(required=True)
    loop = ctypes.create_string_buffer(lib.rvm1_loop_size())
    law = C_LAWS["PID_GRAVITY"]
    gains = np.zeros(law.size)
    assert lib.rvm1_loop_set_gains(loop, law.code, gains.ctypes.data, law.size, 0, 0, None, 1e-4) == 0
    assert lib.rvm1_loop_set_gains(loop, 99, gains.ctypes.data, law.size, 0, 0, None, 1e-4) == -1
    assert lib.rvm1_loop_set_gains(loop, C_LAWS["LTI"].code, gains.ctypes.data, 0, 0, 0, None,
                                   1e-4) == -1
    assert lib.rvm1_loop_set_gains(loop, law.code, gains.ctypes.data, law.size - 1, 0, 0, None,
                                   1e-4) == -2
