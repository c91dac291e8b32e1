"""The FMI host (rvm1.scenarios.host): FMI 2 and 3 alike, statuses, the FMU's log, errors.

Driven with the native plant FMUs (fast); the scenario runner's use of it is covered by
tests/test_scenarios.py.
"""

import logging

import numpy as np
import pytest

from rvm1 import dynamics, load
from rvm1.fmu_interface import vrs
from rvm1.scenarios import FMUError, FMUHost, FMUPlant, RunSpec, run
from rvm1.scenarios.host import ERROR

Q0 = np.array([0.4, 0.7, -1.1, 0.5, 0.3])


@pytest.fixture(scope="module")
def native(plant_fmus):
    return {v: plant_fmus("native", "cad", v) for v in (2, 3)}


@pytest.mark.parametrize("version", (2, 3))
def test_gravity_torque_holds_the_arm_in_both_fmi_versions(native, version):
    robot = load("cad")
    with FMUHost(native[version], f"hold{version}") as host:
        assert host.fmi_version == version
        host.initialize({f"q0[{i + 1}]": q for i, q in enumerate(Q0)})
        np.testing.assert_allclose(host.get_real([f"G[{i}]" for i in range(1, 6)]),
                                   dynamics.gravity(robot, Q0), rtol=1e-12, atol=1e-12)
        io = host.real_io(vrs("q"), vrs("tau"))
        row = np.empty(5)
        for k in range(100):
            io.step(k * 1e-4, 1e-4, dynamics.gravity(robot, Q0))
        io.read(row)
    # friction-free static balance: the arm stays where it started
    np.testing.assert_allclose(row, Q0, atol=1e-9)


@pytest.mark.parametrize("version", (2, 3))
def test_a_refused_step_raises_fmu_error_quoting_the_fmu_and_logs_it(native, version, caplog):
    name = f"faulty{version}"
    with FMUHost(native[version], name) as host:
        host.initialize()
        io = host.real_io(vrs("q"), vrs("tau"))
        with caplog.at_level(logging.WARNING, logger=f"rvm1.fmu.{name}"):
            with pytest.raises(FMUError, match=r"DoStep returned ERROR at t = 0 s: .*tau\[3\]") as info:
                io.step(0.0, 1e-4, [0.0, 0.0, np.nan, 0.0, 0.0])
        assert info.value.status == ERROR and info.value.messages
        assert any(r.name == f"rvm1.fmu.{name}" and "tau[3]" in r.getMessage()
                   and r.levelno == logging.ERROR for r in caplog.records)
        assert host.log[-1][0] == ERROR
        io.step(0.0, 1e-4, np.zeros(5))        # the refusal left the instance usable


def test_unknown_variable_and_missing_file_are_named(native, tmp_path):
    with FMUHost(native[2]) as host:
        with pytest.raises(FMUError, match=r"no variable 'torque\[1\]'"):
            host.get_real(["torque[1]"])
    with pytest.raises(FMUError, match="no such file"):
        FMUHost(tmp_path / "none.fmu")


@pytest.mark.parametrize("version", (2, 3))
def test_state_get_set_restores_the_trajectory(native, version):
    with FMUHost(native[version]) as host:
        host.initialize({f"q0[{i + 1}]": q for i, q in enumerate(Q0)})
        host.set_real(vrs("tau"), [1.0] * 5)
        state = host.get_state()           # the held torque is part of the state
        host.do_step(0.0, 1e-3)
        first = host.get_real(vrs("q"))
        host.set_state(state)
        host.do_step(0.0, 1e-3)
        np.testing.assert_array_equal(host.get_real(vrs("q")), first)
        assert not np.array_equal(first, Q0)
        host.free_state(state)


def test_fmi3_plant_runs_the_paper_loop_like_the_fmi2_one(native):
    spec = RunSpec(duration=0.2, step=1e-4)
    results = []
    for version in (2, 3):
        with FMUPlant(native[version]) as plant:
            results.append(run(spec, plant))
    assert [r.status for r in results] == ["ok", "ok"]
    assert np.ptp(results[0].signals["q[2]"]) > 1e-3          # the arm moved
    for key in ("q[2]", "tau[3]", "p[1]"):
        np.testing.assert_array_equal(results[0].signals[key], results[1].signals[key])


def test_fmu_plant_turns_logging_on_for_pythonfmu_plants_only(native, plant_fmus):
    # decided from the modelDescription FMUHost reads (pythonfmu forwards messages only
    # while loggingOn is true)
    for path, on in ((native[2], False), (native[3], False), (plant_fmus("python"), True)):
        plant = FMUPlant(path)
        try:
            assert plant.host.logging_on is on, path
        finally:
            plant.close()
