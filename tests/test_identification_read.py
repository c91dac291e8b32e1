"""Reading recordings for identification: rvm1's own CSV and .npz, units from the header,
and the README's flow `rvm1 excite` -> `rvm1 run` -> `rvm1 identify` on its output."""

import re

import numpy as np
import pytest

from rvm1.cli import main
from rvm1.identification_data import DataError
from rvm1.identification_read import read_data

N = 5


def signals(n=200, dt=1e-3):
    t = dt * np.arange(n)
    q = np.column_stack([0.1 * (j + 1) * np.sin(t + j) for j in range(N)])
    qd = np.column_stack([0.1 * (j + 1) * np.cos(t + j) for j in range(N)])
    tau = np.column_stack([(j + 1) * np.cos(2 * t + j) for j in range(N)])
    return t, q, qd, tau


def rvm1_header(angle="rad", velocity="rad/s", torque="N*m"):
    return (["time [s]"] + [f"q[{j + 1}] [{angle}]" for j in range(N)]
            + [f"qd[{j + 1}] [{velocity}]" for j in range(N)]
            + [f"tau[{j + 1}] [{torque}]" for j in range(N)] + ["p[1] [m]"])


def write_table(path, header, columns, encoding="utf-8"):
    body = np.column_stack(columns)
    text = ",".join(header) + "\n" + "\n".join(",".join(repr(float(v)) for v in row)
                                               for row in body) + "\n"
    path.write_text(text, encoding=encoding)
    return path


def test_rvm1_csv_with_units_is_read_and_columns_are_reported(tmp_path):
    t, q, qd, tau = signals()
    path = write_table(tmp_path / "run1.csv", rvm1_header(), [t, q, qd, tau, t])
    data = read_data(path)
    np.testing.assert_array_equal(data.q, q)
    np.testing.assert_array_equal(data.qd, qd)
    np.testing.assert_array_equal(data.tau, tau)
    assert "q[1]..q[5] -> q1..q5" in data.columns and "tau[1]..tau[5]" in data.columns


def test_degrees_in_the_header_are_converted(tmp_path):
    t, q, qd, tau = signals()
    path = write_table(tmp_path / "deg.csv", rvm1_header("deg", "deg/s"),
                       [t, np.degrees(q), np.degrees(qd), tau, t])
    data = read_data(path)
    np.testing.assert_allclose(data.q, q, rtol=1e-15)
    np.testing.assert_allclose(data.qd, qd, rtol=1e-15)
    assert "converted from deg" in data.columns


@pytest.mark.parametrize("unit, column", [("grad", "q[1]"), ("N*mm", "tau[1]")])
def test_an_unknown_unit_is_refused_naming_the_column(tmp_path, unit, column):
    t, q, qd, tau = signals()
    header = rvm1_header()
    k = header.index(next(h for h in header if h.startswith(column + " ")))
    header[k] = f"{column} [{unit}]"
    with pytest.raises(DataError, match=rf"deg\.csv: column '{column.replace('[', '.').replace(']', '.')}'"
                                        rf" has unit '{unit.replace('*', '.')}'; expected"):
        read_data(write_table(tmp_path / "deg.csv", header, [t, q, qd, tau, t]))


def test_the_plain_form_with_a_byte_order_mark_is_read(tmp_path):
    t, q, _, tau = signals()
    header = ["t"] + [f"q{j + 1}" for j in range(N)] + [f"tau{j + 1}" for j in range(N)]
    data = read_data(write_table(tmp_path / "bom.csv", header, [t, q, tau], "utf-8-sig"))
    np.testing.assert_array_equal(data.tau, tau)
    assert data.qd is None


def test_rvm1_npz_is_read_with_its_units(tmp_path):
    t, q, qd, tau = signals()
    arrays = {"time": t, **{f"q[{j + 1}]": q[:, j] for j in range(N)},
              **{f"qd[{j + 1}]": np.degrees(qd[:, j]) for j in range(N)},
              **{f"tau[{j + 1}]": tau[:, j] for j in range(N)}}
    units = [f"{k}={'s' if k == 'time' else 'deg/s' if k.startswith('qd') else 'rad' if k.startswith('q') else 'N*m'}"
             for k in arrays]
    np.savez(tmp_path / "run1.npz", __units__=np.array(units), **arrays)
    data = read_data(tmp_path / "run1.npz")
    np.testing.assert_array_equal(data.q, q)
    np.testing.assert_allclose(data.qd, qd, rtol=1e-15)


def test_a_short_last_interval_of_a_decimated_csv_is_dropped(tmp_path):
    t, q, qd, tau = signals(201)
    t[-1] = t[-2] + 0.4e-3                 # rvm1's CSV keeps the run's last sample
    data = read_data(write_table(tmp_path / "run1.csv", rvm1_header(), [t, q, qd, tau, t]))
    assert len(data.t) == 200 and "last row dropped" in data.columns


@pytest.mark.parametrize("content, match", [
    (b"\x00\x01\x02binary", "a binary file"),
    ("t,q1\n".encode("utf-16"), "UTF-16"),
    (b"t,q1,q2,q3,q4,q5,tau1,tau2,tau3,tau4,tau5\n", "header only"),
])
def test_files_that_are_no_recording_are_refused_naming_the_file(tmp_path, content, match):
    path = tmp_path / "odd.csv"
    path.write_bytes(content)
    with pytest.raises(DataError, match=rf"odd\.csv: .*{match}"):
        read_data(path)


def test_a_missing_column_of_an_rvm1_file_is_named(tmp_path):
    t, q, qd, tau = signals()
    header = rvm1_header()
    header[-2] = "torque5 [N*m]"
    with pytest.raises(DataError, match=r"r\.csv: missing column\(s\) tau5"):
        read_data(write_table(tmp_path / "r.csv", header, [t, q, qd, tau, t]))


@pytest.mark.slow
def test_readme_flow_excite_run_identify_recovers_the_simulated_arm(tmp_path, monkeypatch, capsys):
    """The README's "try it on the simulated arm first": identify the cad plant it ran."""
    from rvm1.base_parameters import base_parameters
    from rvm1.parameters import load
    from rvm1.regressor import parameters_from_robot

    monkeypatch.chdir(tmp_path)
    assert main(["excite", "--out", "excite.toml", "--frequency", "0.5", "--harmonics", "3",
                 "--maxiter", "5"]) == 0
    assert main(["run", "excite.toml", "--out", "results/excite", "--no-animation"]) == 0
    for recording in ("results/excite/run1.csv", "results/excite/run1.npz"):
        capsys.readouterr()
        assert main(["identify", recording, "--out", "sim_arm.toml"]) == 0
        assert "q[1]..q[5] -> q1..q5" in capsys.readouterr().err
        cad, got = load("cad"), load("sim_arm.toml")
        base = base_parameters(cad)
        truth, est = base.K @ parameters_from_robot(cad), base.K @ parameters_from_robot(got)
        # the cad plant is the truth; relative to the largest base parameter
        assert np.max(np.abs(est - truth)) < 1e-3 * np.max(np.abs(truth))
        report = (tmp_path / "sim_arm.report.md").read_text()
        assert "| held-out | identified |" in report and "- status: optimal" in report


@pytest.mark.parametrize("option, match", [
    (["--centre-deg", "nan", "0", "0", "0", "0"], r"--centre-deg expects finite numbers"),
    (["--frequency", "inf"], r"--frequency expects finite numbers"),
    (["--frequency", "0"], r"--frequency: expected a number > 0"),
    (["--harmonics", "1000000"], r"--harmonics: expected a whole number from 2 to \d+"),
    (["--range-deg", "10", "10", "0", "10", "10"], r"--range-deg: every limit must be > 0"),
    (["--periods", "0"], r"--periods: expected a whole number from 1"),
])
def test_excite_refuses_bad_options_by_name_with_exit_2(tmp_path, capsys, option, match):
    out = tmp_path / "x.toml"
    assert main(["excite", "--out", str(out), *option]) == 2
    err = capsys.readouterr().err
    assert re.search(match, err) and "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize("option, match", [
    (["--window", "nan"], r"--window: expected auto or a duration > 0"),
    (["--window", "-1"], r"--window: expected auto or a duration > 0"),
    (["--window", "wide"], r"--window: expected auto or a duration > 0"),
    (["--polyorder", "-1"], r"--polyorder: expected a whole number"),
    (["--prior-weight", "-1"], r"--prior-weight: expected a number > 0"),
    (["--max-condition", "nan"], r"--max-condition: expected a number >= 1"),
    (["--holdout", "0.9"], r"--holdout: expected a share"),
])
def test_identify_refuses_bad_options_by_name_with_exit_2(tmp_path, capsys, option, match):
    t, q, qd, tau = signals()
    path = write_table(tmp_path / "run1.csv", rvm1_header(), [t, q, qd, tau, t])
    out = tmp_path / "x.toml"
    assert main(["identify", str(path), "--out", str(out), *option]) == 2
    err = capsys.readouterr().err
    assert re.search(match, err) and "Traceback" not in err and not out.exists()


@pytest.mark.slow
def test_all_zero_torques_are_refused_with_a_message_not_a_traceback(tmp_path, capsys):
    t = 1e-3 * np.arange(3000)
    q = np.column_stack([0.3 * np.sin(2 * np.pi * (0.5 + 0.1 * j) * t + j) for j in range(N)])
    header = ["t"] + [f"q{j + 1}" for j in range(N)] + [f"tau{j + 1}" for j in range(N)]
    path = write_table(tmp_path / "zero.csv", header, [t, q, 0 * q])
    for extra in ([], ["--skip-checks"]):
        assert main(["identify", str(path), "--out", str(tmp_path / "z.toml"), *extra]) == 2
        err = capsys.readouterr().err
        assert "zero.csv: " in err and "Traceback" not in err


def test_an_oversized_csv_is_refused_before_parsing(tmp_path, monkeypatch):
    import rvm1.identification_read as reader
    t, q, qd, tau = signals()
    path = write_table(tmp_path / "big.csv", rvm1_header(), [t, q, qd, tau, t])
    monkeypatch.setattr(reader, "MAX_CSV_BYTES", path.stat().st_size - 1)
    with pytest.raises(DataError, match=r"big\.csv: \d+ MB of CSV, more than identify parses"
                                        r".*pass the run's \.npz"):
        read_data(path)


def test_a_compressed_npz_is_measured_as_it_unpacks(tmp_path, monkeypatch):
    import rvm1.identification_read as reader
    path = tmp_path / "big.npz"
    np.savez_compressed(path, time=np.zeros(200_000), **{f"q[{i}]": np.zeros(200_000)
                                                        for i in range(1, 6)})
    unpacked = 6 * 200_000 * 8
    assert path.stat().st_size < unpacked / 50
    monkeypatch.setattr(reader, "MAX_NPZ_BYTES", unpacked // 2)
    with pytest.raises(DataError, match=r"big\.npz: 10 MB, more than identify reads \(5 MB\)"):
        read_data(path)
