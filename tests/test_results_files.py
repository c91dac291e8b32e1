"""The files of a results folder: decimated CSV with units, full-rate .npz, record_every."""

import json

import numpy as np
import pytest

from rvm1.cli import main as rvm1_main
from rvm1.scenarios import ModelPlant, RunSpec, ScenarioError, run
from rvm1.scenarios.config import loads_scenario
from rvm1.scenarios.metrics import metrics_from_arrays
from rvm1.scenarios.reports.results import (decimated_rows, default_record_every, read_csv,
                                            read_npz, write_csv, write_npz, write_results)
from rvm1.units import signal_unit


@pytest.fixture(scope="module")
def result():
    """A short closed-loop run on the model plant (no FMU): 301 samples at 0.1 ms."""
    r = run(RunSpec(name="short run", duration=0.03, step=1e-4), ModelPlant())
    assert r.status == "ok", r.message
    return r


@pytest.mark.parametrize("every", [1, 7, 10, 300, 301, 1000])
def test_decimated_csv_equals_the_full_rate_data_at_its_samples(result, tmp_path, every):
    data = read_csv(write_csv(result, tmp_path / "r.csv", record_every=every))
    rows = np.arange(0, result.time.size, every)
    if rows[-1] != result.time.size - 1:
        rows = np.append(rows, result.time.size - 1)  # the last sample is always kept
    assert list(data) == ["time"] + list(result.signals)
    np.testing.assert_array_equal(data["time"], result.time[rows])
    for name, values in result.signals.items():
        np.testing.assert_array_equal(data[name], values[rows], err_msg=name)


def test_every_csv_column_names_its_si_unit(result, tmp_path):
    path = write_csv(result, tmp_path / "r.csv", record_every=10)
    header = path.read_text(encoding="utf-8").splitlines()[0].split(",")
    expected = {"time": "s", "q[1]": "rad", "qd[2]": "rad/s", "qdd_ref[3]": "rad/s2",
                "tau[4]": "N.m", "G[5]": "N.m", "p[1]": "m", "e_p[2]": "m", "rpy[3]": "rad",
                "e[1]": "rad", "q_ref[5]": "rad", "p_ref[3]": "m"}
    for name, unit in expected.items():
        assert f"{name} [{unit}]" in header
    assert all(h.endswith("]") and " [" in h for h in header), header


def test_npz_round_trip_keeps_every_signal_at_every_sample_with_units(result, tmp_path):
    data, units = read_npz(write_npz(result, tmp_path / "r.npz"), with_units=True)
    assert list(data) == ["time"] + list(result.signals)
    np.testing.assert_array_equal(data["time"], result.time)
    for name, values in result.signals.items():
        assert data[name].dtype == np.float64
        np.testing.assert_array_equal(data[name], values, err_msg=name)
        assert units[name] == signal_unit(name) != ""
    assert units["time"] == "s"


def test_npz_is_compressed_and_leaves_out_only_the_errors_it_recomputes(result, tmp_path):
    import zipfile
    path = write_npz(result, tmp_path / "r.npz")
    with zipfile.ZipFile(path) as zf:
        members = {i.filename: i for i in zf.infolist()}
    stored = {m[:-len(".npy")] for m in members} - {"__units__", "__format__"}
    errors = {n for n in result.signals if n.startswith(("e[", "e_p["))}
    assert len(errors) == 8
    assert stored == {"time", *result.signals} - errors
    assert all(i.compress_type == zipfile.ZIP_DEFLATED for i in members.values())
    # each recomputed error is the float64 difference the run recorded, not a near copy
    data = read_npz(path)
    for i in range(1, 6):
        assert np.array_equal(data[f"e[{i}]"], result.signals[f"q_ref[{i}]"] - result.signals[f"q[{i}]"])
    raw = sum(a.nbytes for a in result.signals.values()) + result.time.nbytes
    assert path.stat().st_size < 0.8 * raw


def test_npz_keeps_every_float64_bit_pattern_nan_infinities_and_signed_zeros(tmp_path):
    import types
    rng = np.random.default_rng(7)
    odd = np.array([np.nan, -np.nan, np.inf, -np.inf, 0.0, -0.0, 5e-324, -5e-324,
                    np.finfo(float).max, -np.finfo(float).max, 1.0, np.nextafter(1.0, 2.0)])
    noise = rng.integers(0, 2**64, size=1000, dtype=np.uint64).view(np.float64)  # any bits
    signals = {"q[1]": np.concatenate([odd, noise, odd[::-1]]),
               "tau[1]": np.cumsum(rng.normal(size=odd.size * 2 + 1000))}
    t = np.arange(signals["q[1]"].size) * 1e-4
    data = read_npz(write_npz(types.SimpleNamespace(time=t, signals=signals), tmp_path / "r.npz"))
    for name, values in {"time": t, **signals}.items():
        assert data[name].dtype == np.float64
        assert np.array_equal(data[name].view(np.uint64), values.view(np.uint64)), name


def test_npz_written_before_the_byte_planes_still_reads(result, tmp_path):
    """An .npz of plain float64 members (rvm1 before the planes, no ``__format__``)."""
    import zipfile
    path = tmp_path / "old.npz"
    kept = {"time": result.time, **{n: v for n, v in result.signals.items()
                                     if not n.startswith(("e[", "e_p["))}}
    units = np.array([f"{n}={signal_unit(n)}" for n in ["time", *result.signals]])
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, array in {"__units__": units, **kept}.items():
            with zf.open(name + ".npy", "w") as member:
                np.lib.format.write_array(member, np.ascontiguousarray(array))
    data = read_npz(path)
    assert list(data) == ["time", *result.signals]
    for name, values in result.signals.items():
        np.testing.assert_array_equal(data[name], values, err_msg=name)


def test_npz_of_signals_without_errors_reads_back_as_written(tmp_path):
    import types
    t = np.linspace(0.0, 1.0, 11)
    signals = {"q[1]": np.sin(t), "e_p[2]": np.cos(t)}      # no p_ref, p: kept as written
    fake = types.SimpleNamespace(time=t, signals=signals)
    data = read_npz(write_npz(fake, tmp_path / "r.npz"))
    assert list(data) == ["time", "q[1]", "e_p[2]"]
    np.testing.assert_array_equal(data["e_p[2]"], signals["e_p[2]"])


def test_default_csv_rate_is_one_sample_per_millisecond_or_faster():
    assert default_record_every(1e-4) == 10
    assert default_record_every(1e-3) == 1
    assert default_record_every(2e-3) == 1
    assert default_record_every(2.5e-4) == 4


@pytest.mark.parametrize("bad", [0, -1, 2.0, True, "10"])
def test_record_every_must_be_a_whole_number_of_at_least_one(bad):
    with pytest.raises(ValueError, match="record_every"):
        decimated_rows(10, bad)
    toml = f"record_every = {json.dumps(bad) if not isinstance(bad, bool) else 'true'}\n"
    with pytest.raises(ScenarioError, match="record_every: expected a whole number >= 1"):
        loads_scenario(toml, source="s.toml")


def test_scenario_file_record_every_is_read():
    assert loads_scenario("record_every = 4\n").record_every == 4
    assert loads_scenario("duration = 0.1\n").record_every is None


def test_summary_metrics_come_from_the_full_rate_data_not_the_csv(result, tmp_path):
    files = write_results([result], tmp_path, record_every=100)
    row = json.loads(files["summary_json"].read_text())["runs"][0]
    full = read_npz(tmp_path / row["npz"])
    csv = read_csv(tmp_path / row["csv"])
    assert len(csv["time"]) == 4 and len(full["time"]) == result.time.size
    cols = lambda d, key, n: np.column_stack([d[f"{key}[{i}]"] for i in range(1, n + 1)])
    spec = result.spec
    q_final = cols(full, "q_ref", 5)[-1]
    m = metrics_from_arrays(full["time"], cols(full, "q_ref", 5) - cols(full, "q", 5),
                            cols(full, "p_ref", 3) - cols(full, "p", 3), cols(full, "tau", 5),
                            cols(full, "q", 5), q_final, q_final - cols(full, "q_ref", 5)[0],
                            spec, False)
    for key in ("rms_joint_error", "max_joint_error", "max_tool_error", "peak_torque[2]"):
        assert row[key] == pytest.approx(m[key], rel=1e-12)
    # the 4-sample CSV alone would give a different RMS
    e_csv = cols(csv, "q_ref", 5) - cols(csv, "q", 5)
    assert abs(np.sqrt((e_csv ** 2).mean()) - row["rms_joint_error"]) > 1e-9


def test_results_folder_has_no_temporary_files_left(result, tmp_path):
    write_results([result], tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["short_run.csv", "short_run.npz", "summary.json", "summary.md",
         "fig10_joint_angles.png", "fig12_joint_errors_234.png", "fig12_joint_errors_all.png",
         "fig13_tool_error.png"])


def test_cli_record_every_rejects_zero_with_a_message(capsys):
    with pytest.raises(SystemExit) as exc:
        rvm1_main(["run", "scenarios/paper.toml", "--record-every", "0"])
    assert exc.value.code == 2
    assert "--record-every" in capsys.readouterr().err


def test_npz_read_of_some_signals_equals_those_of_the_whole_read(result, tmp_path):
    path = write_npz(result, tmp_path / "r.npz")
    whole = read_npz(path)
    some = read_npz(path, names=("time", "e[2]", "tau[5]", "not a signal"))
    assert list(some) == ["time", "e[2]", "tau[5]"]       # the file's order; e[2] recomputed
    for name, values in some.items():
        np.testing.assert_array_equal(values, whole[name], err_msg=name)


def test_npz_of_an_unknown_format_is_refused_naming_it(result, tmp_path):
    """A ``__format__`` this rvm1 does not know (a later one) is refused, not read as
    plain float64 members (which would be wrong numbers)."""
    path = write_npz(result, tmp_path / "r.npz")
    members = dict(np.load(path, allow_pickle=False))
    members["__format__"] = np.array("rvm1 float64 planes/2")
    np.savez(tmp_path / "later.npz", **members)
    with pytest.raises(ValueError, match=r"later\.npz: npz format 'rvm1 float64 planes/2'"):
        read_npz(tmp_path / "later.npz")
