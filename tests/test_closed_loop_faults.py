"""A closed-loop FMU never crashes or hangs its host: a serialized state with a sample
counter out of range, and a doStep over 1e9 samples, are refused with a message. Each
case runs in a subprocess, so a crash fails the test instead of killing pytest."""

import subprocess
import sys
import textwrap

import pytest

from rvm1.component_build import build_component_fmu
from rvm1.scenarios import RunSpec
from rvm1.scenarios.exports.components import closed_loop_component, controller_law
from rvm1.scenarios.loop import _prepare


@pytest.fixture(scope="module")
def closed_loop(tmp_path_factory):
    """The closed-loop FMUs (FMI 2.0 and 3.0) of a 20 ms paper-like run."""
    spec = RunSpec(duration=0.02, move_time=0.015)
    plant_robot, _, _, sampled, _, ref, q0 = _prepare(spec)
    law, out = controller_law(sampled), tmp_path_factory.mktemp("faults")
    return {v: build_component_fmu(closed_loop_component(f"RVM1LoopFaults_fmi{v}", law, ref,
                                                         plant_robot, q0, spec.h_max, spec.step,
                                                         spec.duration), out, v)
            for v in (2, 3)}


_OPEN = """
import numpy as np
from fmpy import extract, instantiate_fmu, read_model_description
from fmpy.fmi1 import FMICallException
path = {path!r}
md = read_model_description(path)
fmu = instantiate_fmu(extract(path), md, fmi_type="CoSimulation")
if md.fmiVersion.startswith("2"):
    fmu.setupExperiment(startTime=0.0)
fmu.enterInitializationMode()
fmu.exitInitializationMode()
"""


def _in_subprocess(path, code: str):
    """Run ``code`` on an initialised instance ``fmu`` of ``path`` (fmpy only) in a fresh process."""
    script = _OPEN.format(path=str(path)) + textwrap.dedent(code)
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=300)


def _read(out):
    """The verdict words the script printed, and the FMU's error messages (fmpy prints its
    log as "[ERROR] ..."); the process must have exited cleanly."""
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.splitlines()
    verdicts = [line.split()[0].rstrip(":") for line in lines
                if line.startswith(("refused", "accepted", "then"))]
    return verdicts, [line for line in lines if line.startswith("[ERROR]")]


@pytest.mark.parametrize("version", [2, 3])
def test_a_serialized_state_whose_sample_counter_is_not_its_time_is_refused(closed_loop, version):
    """Negative (it read before the reference table), or past the time the state carries
    (it was accepted, holding the last reference row while the FMU's time said otherwise)."""
    out = _in_subprocess(closed_loop[version], """
        v3 = md.fmiVersion.startswith("3")
        get = fmu.serializeFMUState if v3 else fmu.serializeFMUstate
        put = fmu.deserializeFMUState if v3 else fmu.deSerializeFMUstate
        state_of = fmu.getFMUState if v3 else fmu.getFMUstate
        set_state = fmu.setFMUState if v3 else fmu.setFMUstate
        states = []
        for k in range(3):
            states.append(np.frombuffer(bytes(get(state_of())), dtype=np.uint8).copy())
            fmu.doStep(k * 1e-4, 1e-4)
        words = [s[: len(s) // 8 * 8].view(np.int64) for s in states]
        counter = np.flatnonzero((words[0] == 0) & (words[1] == 1) & (words[2] == 2))
        assert counter.size >= 1, "no sample counter found in the serialized state"
        for value in (-1, -10**9, 10**8, 3):
            bad = words[2].copy()
            bad[counter] = value
            set_state(put(bad.view(np.uint8).tobytes()))
            try:
                fmu.doStep(2e-4, 1e-4)
            except FMICallException as exc:
                print("refused:", exc)
            else:
                print("accepted", value)
    """)
    verdicts, log = _read(out)
    assert verdicts == ["refused"] * 4, out.stdout
    assert sum("sample counter" in m and "negative" in m for m in log) == 2, out.stdout
    assert sum("is not the sample of the time t = 0.0002" in m for m in log) == 2, out.stdout


@pytest.mark.parametrize("version", [2, 3])
def test_a_do_step_over_a_billion_samples_is_refused_at_once(closed_loop, version):
    out = _in_subprocess(closed_loop[version], """
        for h in (1e5, 1e20):
            try:
                fmu.doStep(0.0, h)
            except FMICallException as exc:
                print("refused:", exc)
            else:
                print("accepted", h)
        fmu.doStep(0.0, 1e-3)          # the instance is still usable
        print("then stepped")
    """)
    verdicts, log = _read(out)
    assert verdicts == ["refused", "refused", "then"], out.stdout
    assert sum("limit 1000000" in m for m in log) == 2, out.stdout
