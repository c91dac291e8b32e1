"""Runs with the same quintic reference share it (a sweep's runs): read-only arrays, the
same values as a reference computed afresh, and each run's signals its own."""

import numpy as np
import pytest

from rvm1.parameters import load
from rvm1.scenarios import ModelPlant, RunSpec, run
from rvm1.scenarios.metrics import tool_reference
from rvm1.scenarios.references import Pose, reference

T = 1e-3 * np.arange(1001)
A, B = Pose((0.25, 0.0, 0.05), (180, 0, 0)), Pose((0.15, 0.25, -0.05), (180, 0, 45))


def quintic(final):
    return reference(load("cad"), "quintic", A, final, T, 0.1, 0.5)


def test_the_same_inputs_share_one_read_only_reference():
    first, again = quintic(B), quintic(B)
    assert again.q is first.q and again.qd is first.qd
    for a in (first.t, first.q, first.qd, first.qdd, first.q_initial, first.q_final):
        with pytest.raises(ValueError, match="read-only"):
            a[0] = 1.0


def test_other_inputs_get_their_own_reference_and_the_first_comes_back_equal():
    first = quintic(B)
    q, qd, qdd = first.q.copy(), first.qd.copy(), first.qdd.copy()
    other = quintic(Pose((0.2, 0.1, 0.0), (180, 0, 10)))
    assert not np.array_equal(other.q, q)
    back = quintic(B)
    for got, want in ((back.q, q), (back.qd, qd), (back.qdd, qdd)):
        np.testing.assert_array_equal(got, want)
    # the quintic's own identities: rest at both ends, half way at mid-move
    np.testing.assert_array_equal(back.q[0], back.q_initial)
    np.testing.assert_allclose(back.q[-1], back.q_final, atol=1e-15)
    mid = np.searchsorted(T, 0.35)
    np.testing.assert_allclose(back.q[mid], 0.5 * (back.q_initial + back.q_final), atol=1e-12)
    assert not back.qd[0].any() and not back.qd[-1].any()


def test_runs_sharing_a_reference_get_writable_signals_and_the_right_tool_reference():
    spec = RunSpec(name="a", duration=0.02, step=1e-4)
    plant = ModelPlant()
    one, two = run(spec, plant), run(spec.replace(name="b"), plant)
    assert one.status == two.status == "ok"
    q_ref = np.column_stack([one.signals[f"q_ref[{i}]"] for i in range(1, 6)])
    want = tool_reference(load(spec.plant_params), q_ref)
    for r in (one, two):
        for k in range(3):
            p_ref = r.signals[f"p_ref[{k + 1}]"]
            np.testing.assert_array_equal(p_ref, want[:, k])
            p_ref[0] += 0.0                         # each run's own, writable array
    assert one.signals["p_ref[1]"] is not two.signals["p_ref[1]"]
