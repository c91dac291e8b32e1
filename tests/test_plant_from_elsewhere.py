"""The FMU a user names is the FMU that runs: the fast loop steps the plant through the
FMU's own FMI functions, so a plant FMU from elsewhere (here the shipped one with a
wrapped binary) changes the results, and FMI 3.0 plants get the fast loop too."""

import numpy as np
import pytest

from rvm1.fmu_interface import start_values, vrs
from rvm1.parameters import load
from rvm1.scenarios import RunSpec, run
from rvm1.scenarios.host import FMUHost
from rvm1.scenarios.plants import fmu_path

from plant_wrapper import wrap_plant_fmu

SCALE = 1 + 1e-4


@pytest.fixture(scope="module")
def wrapped(tmp_path_factory):
    shipped = fmu_path("native")
    return shipped, wrap_plant_fmu(shipped, tmp_path_factory.mktemp("wrapped") / "plant.fmu", SCALE)


def _q(result):
    return np.column_stack([result.signals[f"q[{i}]"] for i in range(1, 6)])


def test_the_wrapped_binary_scales_the_torque_it_is_given(wrapped):
    """The wrapper's effect, checked through plain FMI calls: stepping it with tau is
    stepping the shipped FMU with SCALE * tau, to the bit."""
    shipped, other = wrapped
    robot, tau = load("cad"), np.array([0.4, -3.0, 1.2, 0.3, -0.05])
    q = {}
    for key, path, torque in (("shipped", shipped, SCALE * tau), ("other", other, tau),
                              ("plain", shipped, tau)):
        with FMUHost(path, key) as host:
            host.initialize(start_values(robot))
            host.set_real(vrs("tau"), torque)
            for k in range(20):
                host.do_step(k * 1e-3, 1e-3)
            q[key] = host.get_real(vrs("q"))
    np.testing.assert_array_equal(q["other"], q["shipped"])
    assert np.abs(q["other"] - q["plain"]).max() > 1e-9


def test_a_plant_fmu_from_elsewhere_changes_the_results_of_the_default_loop(wrapped):
    shipped, other = wrapped
    spec = RunSpec(duration=0.3, move_time=0.25)
    ours, theirs = run(spec.replace(fmu=str(shipped))), run(spec.replace(fmu=str(other)))
    assert ours.status == theirs.status == "ok", (ours.message, theirs.message)
    assert ours.loop == theirs.loop == "native"
    diff = np.abs(_q(theirs) - _q(ours)).max()
    # 1e-4 more torque: a small, nonzero change of the trajectory
    assert 1e-10 < diff < 1e-3
    # and it is the wrapped FMU's own run: the Python loop over it agrees
    python = run(spec.replace(fmu=str(other), loop="python"))
    assert python.status == "ok" and python.loop == "python"
    assert np.abs(_q(python) - _q(theirs)).max() <= 1e-12


def test_fmi3_plant_fmus_get_the_fast_loop_with_the_fmi2_results(plant_fmus):
    fmi3 = plant_fmus("native", "cad", 3)
    spec = RunSpec(duration=0.2, move_time=0.15)
    fast3, slow3 = run(spec.replace(fmu=str(fmi3))), run(spec.replace(fmu=str(fmi3), loop="python"))
    fast2 = run(spec)
    assert (fast3.loop, slow3.loop, fast2.loop) == ("native", "python", "native")
    assert fast3.status == slow3.status == fast2.status == "ok"
    assert np.abs(_q(fast3) - _q(slow3)).max() <= 1e-12
    assert np.abs(_q(fast3) - _q(fast2)).max() <= 1e-12
