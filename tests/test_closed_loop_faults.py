"""A closed-loop FMU never crashes or hangs its host: a serialized state with a sample
counter out of range, and a doStep over 1e9 samples, are refused with a message. Each
case runs in a subprocess, so a crash fails the test instead of killing pytest."""

import subprocess
import sys
import textwrap

import pytest

from rvm1.scenarios.config import load_scenario
from rvm1.scenarios.export import export_run

from test_export import PAPER


@pytest.fixture(scope="module")
def closed_loop(tmp_path_factory):
    spec = next(r for r in load_scenario(PAPER).runs if r.name == "cad").replace(duration=0.02)
    return export_run(spec, tmp_path_factory.mktemp("faults"))["closed_loop"]


def _in_subprocess(code: str):
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                          text=True, timeout=300)


@pytest.mark.parametrize("version", [2, 3])
def test_a_serialized_state_with_a_negative_sample_counter_is_refused(closed_loop, version):
    out = _in_subprocess(f"""
        import numpy as np
        from rvm1.scenarios.host import FMUError, FMUHost
        with FMUHost({str(closed_loop[version])!r}, "loop") as host:
            host.initialize({{}}, 0.0)
            fmu = host.fmu
            get = fmu.serializeFMUState if {version} == 3 else fmu.serializeFMUstate
            put = fmu.deserializeFMUState if {version} == 3 else fmu.deSerializeFMUstate
            states = []
            for k in range(3):
                state = host.get_state()
                states.append(np.frombuffer(bytes(get(state)), dtype=np.uint8).copy())
                host.free_state(state)
                host.do_step(k * 1e-4, 1e-4)
            words = [s[: len(s) // 8 * 8].view(np.int64) for s in states]
            counter = np.flatnonzero((words[0] == 0) & (words[1] == 1) & (words[2] == 2))
            assert counter.size >= 1, "no sample counter found in the serialized state"
            for value in (-1, -10**9):
                bad = words[2].copy()
                bad[counter] = value
                try:
                    state = put(bad.view(np.uint8).tobytes())
                    host.set_state(state)
                    host.do_step(2e-4, 1e-4)
                except FMUError as exc:
                    print("refused:", exc)
                else:
                    print("accepted", value)
    """)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.splitlines()
    assert len(lines) == 2 and all(line.startswith("refused:") for line in lines), out.stdout
    assert all("sample counter" in line and "negative" in line for line in lines), out.stdout


@pytest.mark.parametrize("version", [2, 3])
def test_a_do_step_over_a_billion_samples_is_refused_at_once(closed_loop, version):
    out = _in_subprocess(f"""
        from rvm1.scenarios.host import FMUError, FMUHost
        with FMUHost({str(closed_loop[version])!r}, "loop") as host:
            host.initialize({{}}, 0.0)
            for h in (1e5, 1e20):
                try:
                    host.do_step(0.0, h)
                except FMUError as exc:
                    print("refused:", exc)
                else:
                    print("accepted", h)
            host.do_step(0.0, 1e-3)          # the instance is still usable
            print("then stepped")
    """)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.splitlines()
    assert lines[-1] == "then stepped" and len(lines) == 3, out.stdout
    assert all(line.startswith("refused:") and "limit" in line for line in lines[:2]), out.stdout
