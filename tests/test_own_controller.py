"""A user's controller file next to a scenario file runs with no environment tricks.

The scenario names ``controller = "myctrl:pd_ff"``; ``myctrl.py`` sits beside it and
imports a sibling module. The runner passes ``model`` and ``dt`` (the communication
step) as the factory contract says (README, "Your own controller and parameter set").
"""

from __future__ import annotations

import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from rvm1.controllers import ControllerError, resolve_factory
from rvm1.scenarios import ModelPlant, run
from rvm1.scenarios.config import load_scenario

MYCTRL = '''
import control as ct
import numpy as np
from rvm1.controllers import SIGNALS, TAU
from rvm1.dynamics import gravity
from mygains import KP, KD       # a sibling module of this file

SEEN = {}

def pd_ff(model, dt, Kp=KP, Kd=KD):
    """PD + model gravity, discrete at the communication step dt [s]."""
    SEEN["dt"] = dt
    Kp, Kd = np.asarray(Kp, float), np.asarray(Kd, float)
    def out(t, x, u, p):
        return Kp * (u[0:5] - u[10:15]) + Kd * (u[5:10] - u[15:20]) + gravity(model, u[10:15])
    inputs = SIGNALS["q_ref"] + SIGNALS["qd_ref"] + SIGNALS["q"] + SIGNALS["qd"]
    return ct.nlsys(None, out, inputs=inputs, outputs=TAU, dt=dt, name="pd_ff")
'''

SCENARIO = '''
title = "own controller"
controller = "myctrl:pd_ff"
duration = 0.05
step = 2e-4
[controller_params]
Kd = [2.0, 8.0, 5.0, 2.0, 1.0]
'''


@pytest.fixture
def user_folder(tmp_path, monkeypatch):
    folder = tmp_path / "project"
    folder.mkdir()
    (folder / "myctrl.py").write_text(MYCTRL)
    (folder / "mygains.py").write_text("KP = (18.0, 56.0, 20.0, 40.0, 6.0)\nKD = (1.0,) * 5\n")
    (folder / "own.toml").write_text(SCENARIO)
    monkeypatch.chdir(tmp_path)          # not the folder of the scenario
    yield folder
    sys.modules.pop("mygains", None)


@pytest.mark.slow
def test_controller_module_next_to_the_scenario_runs_without_pythonpath(user_folder):
    path_before = list(sys.path)
    spec = load_scenario(user_folder / "own.toml").runs[0]
    user = run(spec, ModelPlant())
    assert sys.path == path_before
    assert user.status == "ok", user.message
    # The same law through the shipped factory (model gravity): the same trajectory.
    shipped = run(spec.replace(controller="pd_gravity",
                               controller_params={"Kd": [2.0, 8.0, 5.0, 2.0, 1.0],
                                                  "gravity": "model"}), ModelPlant())
    assert shipped.status == "ok"
    for i in range(1, 6):
        np.testing.assert_allclose(user.signals[f"q[{i}]"], shipped.signals[f"q[{i}]"],
                                   rtol=0, atol=1e-12)
    module = sys.modules[resolve_factory("myctrl:pd_ff", user_folder).__module__]
    assert module.SEEN["dt"] == pytest.approx(2e-4)


def test_two_scenario_folders_with_the_same_module_name_get_their_own_module(tmp_path):
    factories = []
    for k in (1, 2):
        folder = tmp_path / f"p{k}"
        folder.mkdir()
        (folder / "ctrl.py").write_text(f"def make(model):\n    return {k}\n")
        factories.append(resolve_factory("ctrl:make", folder))
    assert [f(None) for f in factories] == [1, 2]
    assert "ctrl" not in sys.modules


def test_a_missing_module_names_the_folder_it_looked_in(tmp_path):
    with pytest.raises(ControllerError, match=r"cannot import 'nosuch'.*not found as a file in"):
        resolve_factory("nosuch:f", tmp_path)


def test_a_module_that_fails_on_import_is_reported_with_its_error(tmp_path):
    (tmp_path / "broken.py").write_text(textwrap.dedent("""
        raise RuntimeError("half-written file")
    """))
    with pytest.raises(ControllerError, match="RuntimeError: half-written file"):
        resolve_factory("broken:f", tmp_path)


EXAMPLES = Path(__file__).resolve().parents[1] / "docs" / "examples"


@pytest.mark.slow
def test_shipped_example_scenario_runs_with_its_own_controller_and_payload_set(monkeypatch,
                                                                               tmp_path):
    """docs/examples/own.toml: myctrl.py and payload.toml next to it, run from elsewhere.

    The payload set differs from cad by the payload and friction only. With the exact
    inverse-dynamics feed-forward the PD loop only corrects the sampling error, so it
    tracks far better than the paper's PD + gravity law with the same gains.
    """
    import rvm1
    monkeypatch.chdir(tmp_path)
    spec = load_scenario(EXAMPLES / "own.toml").runs[0].replace(duration=0.3)
    robot, cad = rvm1.load(spec.plant_params), rvm1.load("cad")
    assert robot.payload == 0.5 and robot.has_friction
    np.testing.assert_array_equal(robot.masses, cad.masses)
    np.testing.assert_array_equal(robot.inertia_eff[:4], cad.inertia_eff[:4])
    result = run(spec, ModelPlant())
    paper_law = run(spec.replace(controller="pd_gravity", controller_params={}), ModelPlant())
    assert result.status == paper_law.status == "ok", result.message
    assert result.metrics["rms_joint_error"] < 0.01 * paper_law.metrics["rms_joint_error"]
