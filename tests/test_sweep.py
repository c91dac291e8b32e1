"""Parameter sweeps: sweep files, sampling, designs, Dask execution, resume and summaries.

The orchestration is tested first against a tiny stand-in simulator (``Toy``, pickled by
value to the Dask workers) whose metrics are known functions of the inputs; the tests at
the end run the real scenario runner on the pythonfmu plant FMU. About 750 lines in one
file: the stand-in, its sweep files and the local cluster fixture are shared by all of it.
"""

from __future__ import annotations

import io
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path

import cloudpickle
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rvm1.fmu_interface import start_values
from rvm1.parameters import load
from rvm1.scenarios.sweeps import study as sw
from rvm1.scenarios.sweeps import backend as sweep_backend
from rvm1.scenarios.sweeps.design import GROUPS, SweepError, draw_sample, expand, load_sweep
from rvm1.scenarios.sweeps.summary import sensitivity, spearman, standardized_regression
from rvm1.scenarios.sweeps.table import TABLE_NAME, read_rows, write_table

# Dask workers cannot import this test module: ship its stand-in by value.
cloudpickle.register_pickle_by_value(sys.modules[__name__])

CLUSTER_TIMEOUT = 60


# ------------------------------------------------------------------- stand-in simulator

class Toy:
    """A stand-in simulator: metrics are known functions of the plant values and gains.

    ``rms`` = kp_scale * m[3] + 10 * com[2,1] (so the sensitivity ranking is known),
    ``peak`` = kd_scale * m[5]; a kp_scale > 3 "diverges", a kd_scale > 3 raises.
    """

    metric_names = ("rms", "peak", "diverged")

    def __init__(self, delay: float = 0.0):
        self.delay = delay

    def prepare(self, sweep, points):
        base = {k: v for k, v in start_values(load("cad")).items() if not k.startswith("q")}
        out = []
        for point in points:
            values, error = sw.plant_values(base, point.draws)
            job = dict(values=values, kp=point.settings.get("kp_scale", 1.0),
                       kd=point.settings.get("kd_scale", 1.0))
            out.append(sw.Prepared(point, sw.point_inputs(point, values), str(sweep.scenario),
                                   job, error))
        return out

    def open_plant(self, fmu_path):
        return {"bytes": Path(fmu_path).read_bytes(), "pid": os.getpid()}

    def close_plant(self, plant):
        plant.clear()

    def run(self, job, fmu_path, plant):
        assert plant["bytes"] == Path(fmu_path).read_bytes()
        time.sleep(self.delay)
        if job["kd"] > 3:
            raise RuntimeError(f"toy failure at kd_scale={job['kd']}")
        v = job["values"]
        metrics = {"rms": job["kp"] * v["m[3]"] + 10 * v["com[2,1]"],
                   "peak": job["kd"] * v["m[5]"], "diverged": job["kp"] > 3}
        if job["kp"] > 3:
            return "diverged", f"toy divergence at kp_scale={job['kp']}", metrics
        return "ok", "", metrics


def write_sweep(folder: Path, body: str, name: str = "s.toml") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "base.toml").write_text("# stand-in scenario\n")
    path = folder / name
    path.write_text('[sweep]\nscenario = "base.toml"\n' + body)
    return path


MC = """seed = 7
samples = 10
[grid]
kp_scale = [1.0, 2.0]
[[perturb]]
target = ["mass", "com"]
relative = 0.1
"""


def table_without_wall_time(result):
    return [{k: v for k, v in row.items() if k not in ("wall_time_s", "worker")}
            for row in result.rows]


# ----------------------------------------------------------------------- sweep files

@pytest.mark.parametrize("body, key, expected", [
    ('seed = 1\n[[perturb]]\ntarget = "masses"\nrelative = 0.1\n', "perturb[0].target",
     "expected one of the groups"),
    ('seed = 1\n[[perturb]]\ntarget = "mass"\nrelative = -0.1\n', "perturb[0].relative",
     "expected a number > 0"),
    ('seed = 1\n[[perturb]]\ntarget = "mass"\n', "perturb[0]", "exactly one of relative"),
    ('seed = 1\n[[perturb]]\ntarget = "mass"\nrelative = 0.1\nlinks = [0, 6]\n',
     "perturb[0].links", "link indices 1..5"),
    ('[[perturb]]\ntarget = "mass"\nrelative = 0.1\n', "sweep.seed", "required with"),
    ('samples = 3\n', "sweep.samples", "needs at least one [[perturb]]"),
    ('design = "latin"\n', "sweep.design", "expected one of 'product', 'zip'"),
    ('design = "zip"\n[grid]\nkp_scale = [1.0, 2.0]\nkd_scale = [1.0]\n', "grid",
     "same length"),
    ('[grid]\nkp_gain = [1.0]\n', "grid", "unknown key(s) kp_gain"),
    ('[grid]\nstep = [1e-4, -1e-4]\n', "grid.step", "expected a number > 0"),
    ('[grid]\nkp_scale = [1.0, 1.0]\n', "grid.kp_scale", "distinct"),
    ('seed = 1\n[[perturb]]\ntarget = "mass"\nrelative = 0.1\n'
     '[[perturb]]\ntarget = "m[2]"\nabsolute = 0.1\n', "perturb[1].target",
     "already perturbed by perturb[0]"),
    ('seed = 1\n[[perturb]]\ntarget = "q0[1]"\nabsolute = 0.1\n', "perturb[0].target",
     "FMU parameter"),
    ('colour = 1\n', "sweep", "unknown key(s) colour"),
])
def test_invalid_sweep_file_names_file_key_and_expectation(tmp_path, body, key, expected):
    path = write_sweep(tmp_path, body)
    with pytest.raises(SweepError) as info:
        load_sweep(path)
    message = str(info.value)
    assert str(path) in message and f"[{key}]" in message and expected in message


def test_missing_scenario_is_reported_before_any_run(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('[sweep]\nscenario = "nowhere.toml"\n')
    with pytest.raises(SweepError, match=r"\[sweep.scenario\].*nowhere.toml does not exist"):
        load_sweep(path)


def test_unknown_metric_is_reported_before_any_run(tmp_path):
    path = write_sweep(tmp_path, 'metrics = ["rms", "speed"]\n')
    with pytest.raises(SweepError, match=r"\[sweep.metrics\]: unknown metric\(s\) speed"):
        sw.run_sweep(path, tmp_path / "out", workers=0, backend=Toy(), progress=False)
    assert not (tmp_path / "out" / TABLE_NAME).exists()


# -------------------------------------------------------------------------- sampling

def test_sample_draws_do_not_depend_on_sample_count_or_grid(tmp_path):
    small = load_sweep(write_sweep(tmp_path, MC.replace("samples = 10", "samples = 3"), "a.toml"))
    large = load_sweep(write_sweep(tmp_path, MC.replace("kp_scale = [1.0, 2.0]",
                                                        "kp_scale = [3.0]"), "b.toml"))
    for s in range(3):
        assert draw_sample(small, s) == draw_sample(large, s)
    points = expand(large)
    assert points[0].draws == draw_sample(large, 0) and points[0].draws != points[1].draws


def test_uniform_relative_draws_fill_the_band_and_normal_draws_have_the_set_spread(tmp_path):
    path = write_sweep(tmp_path, 'seed = 3\nsamples = 2000\n[[perturb]]\ntarget = "m[1]"\n'
                       'relative = 0.1\n[[perturb]]\ntarget = "a23"\nabsolute = 0.002\n'
                       'distribution = "normal"\n')
    sweep = load_sweep(path)
    d_uniform = np.array([draw_sample(sweep, s)["m[1]"][1] for s in range(2000)])
    d_normal = np.array([draw_sample(sweep, s)["a23"][1] for s in range(2000)])
    assert d_uniform.min() >= -0.1 and d_uniform.max() <= 0.1
    assert d_uniform.min() < -0.095 and d_uniform.max() > 0.095
    # Uniform on [-a, a] has standard deviation a/sqrt(3); 2000 draws give ~2 % precision.
    assert d_uniform.std() == pytest.approx(0.1 / math.sqrt(3), rel=0.06)
    assert d_normal.std() == pytest.approx(0.002, rel=0.06)
    assert abs(d_normal.mean()) < 4 * 0.002 / math.sqrt(2000)


def test_relative_and_absolute_perturbations_apply_to_the_base_values(tmp_path):
    path = write_sweep(tmp_path, 'seed = 3\n[[perturb]]\ntarget = "mass"\nlinks = [2]\n'
                       'relative = 0.1\n[[perturb]]\ntarget = "g[3]"\nabsolute = 0.5\n')
    sweep = load_sweep(path)
    base = start_values(load("cad"))
    draws = draw_sample(sweep, 0)
    values, error = sw.plant_values(base, draws)
    assert error is None and set(draws) == {"m[2]", "g[3]"}
    assert values["m[2]"] == pytest.approx(4.961 * (1 + draws["m[2]"][1]), rel=1e-15)
    assert values["g[3]"] == pytest.approx(-9.81 + draws["g[3]"][1], rel=1e-15)
    assert all(values[k] == base[k] for k in base if k not in draws)


def test_a_shared_draw_scales_each_inertia_tensor_as_a_whole(tmp_path):
    path = write_sweep(tmp_path, 'seed = 5\nsamples = 20\n[[perturb]]\ntarget = "inertia"\n'
                       'relative = 0.1\nshare = "link"\n')
    sweep = load_sweep(path)
    base = start_values(load("cad"))
    for s in range(20):
        values, error = sw.plant_values(base, draw_sample(sweep, s))
        assert error is None
        for i in range(1, 6):
            names = GROUPS["inertia"](i)
            ratios = np.array([values[n] / base[n] for n in names if base[n] != 0])
            assert np.ptp(ratios) < 1e-15 and abs(ratios[0] - 1) <= 0.1


def test_independent_inertia_draws_breaking_the_triangle_inequality_are_errors(tmp_path):
    # cad link 3 has Ixx = Iyy = 0.234 and Izz = 0.0034: |Ixx - Iyy| <= Izz allows only
    # about 1.5 % of independent relative change, so +-10 % draws mostly break it.
    path = write_sweep(tmp_path, 'seed = 5\nsamples = 20\n[[perturb]]\ntarget = "inertia"\n'
                       'links = [3]\nrelative = 0.1\n')
    sweep = load_sweep(path)
    base = start_values(load("cad"))
    errors = [sw.plant_values(base, draw_sample(sweep, s))[1] for s in range(20)]
    bad = [e for e in errors if e]
    assert bad and len(bad) < 20
    assert all("triangle inequality" in e and "Ixx[3]" in e for e in bad)


def test_product_and_zip_designs_enumerate_grid_times_samples(tmp_path):
    body = 'seed = 1\nsamples = 3\n[grid]\nkp_scale = [1.0, 2.0]\nkd_scale = [0.5, 1.5]\n' \
           '[[perturb]]\ntarget = "m[1]"\nrelative = 0.1\n'
    product = load_sweep(write_sweep(tmp_path, body, "p.toml"))
    zipped = load_sweep(write_sweep(tmp_path, 'design = "zip"\n' + body, "z.toml"))
    points = expand(product)
    assert len(points) == product.n_runs == 12
    assert [p.index for p in points] == list(range(12))
    assert {(p.settings["kp_scale"], p.settings["kd_scale"]) for p in points} == \
        {(1.0, 0.5), (1.0, 1.5), (2.0, 0.5), (2.0, 1.5)}
    zpoints = expand(zipped)
    assert len(zpoints) == zipped.n_runs == 6
    assert {(p.settings["kp_scale"], p.settings["kd_scale"]) for p in zpoints} == \
        {(1.0, 0.5), (2.0, 1.5)}
    # Common random numbers: every grid point sees samples 0..2 with the same draws.
    assert [p.draws for p in points[:3]] == [p.draws for p in points[3:6]]


# ---------------------------------------------------------------------- sensitivity

def test_spearman_is_one_for_monotone_relations_and_nan_for_constants(rng):
    x = rng.normal(size=50)
    assert spearman(x, np.exp(3 * x)) == pytest.approx(1.0)      # monotone, non-linear
    assert spearman(x, -x ** 3) == pytest.approx(-1.0)
    x_ties = np.array([1.0, 1.0, 2.0, 3.0])                       # ties: average ranks 1.5 1.5 3 4
    r = np.array([1.5, 1.5, 3.0, 4.0]) - 2.5
    y = np.array([4.0, 3.0, 2.0, 1.0])
    s = np.array([4.0, 3.0, 2.0, 1.0]) - 2.5
    assert spearman(x_ties, y) == pytest.approx(r @ s / np.sqrt((r @ r) * (s @ s)))
    assert math.isnan(spearman(np.ones(5), x[:5]))


def test_standardized_regression_recovers_a_linear_model(rng):
    X = rng.normal(size=(500, 3)) * [1.0, 10.0, 0.1]
    y = 2.0 * X[:, 0] + 0.3 * X[:, 1] + 0.0 * X[:, 2]
    coef, r2 = standardized_regression(X, y)
    # SRC_k = b_k * std(x_k) / std(y)
    expected = np.array([2.0, 0.3, 0.0]) * X.std(axis=0) / y.std()
    assert np.allclose(coef, expected, atol=1e-10) and r2 == pytest.approx(1.0)


def test_sensitivity_ranks_the_input_that_moves_the_metric(tmp_path):
    path = write_sweep(tmp_path, 'seed = 11\nsamples = 60\n[[perturb]]\n'
                       'target = ["m[3]", "m[4]", "com[2,1]"]\nrelative = 0.1\n')
    result = sw.run_sweep(path, tmp_path / "out", workers=0, backend=Toy(), progress=False)
    sens = sensitivity(result.rows, load_sweep(path).factor_columns, ("rms", "peak"))
    ranking = {name: (rho, src) for name, rho, src in sens["rms"]["ranking"]}
    # rms = m[3] + 10 com[2,1]: m[3] (2.172 +-10 %) spreads it 1.74x more than com[2,1]
    # (0.125 +-10 %, x10); m[4] does not enter it at all.
    assert list(ranking) == ["m[3]", "com[2,1]", "m[4]"]
    cols = {n: np.array([float(r[n]) for r in result.rows]) for n in ("m[3]", "com[2,1]", "rms")}
    for name, b in (("m[3]", 1.0), ("com[2,1]", 10.0)):
        assert ranking[name][1] == pytest.approx(b * cols[name].std() / cols["rms"].std(), rel=1e-9)
    assert abs(ranking["m[4]"][1]) < 1e-9 and abs(ranking["m[4]"][0]) < 0.4
    assert sens["rms"]["r2"] == pytest.approx(1.0, abs=1e-9)
    assert "peak" not in sens   # m[5] is not perturbed: constant metric, nothing to rank


# ----------------------------------------------------------------- execution (stand-in)

@pytest.fixture(scope="module")
def local_cluster():
    """One 2-worker cluster of the sweeps' settings (processes, 1 thread each)."""
    from rvm1.scenarios.sweeps.workers import local_cluster
    cluster = local_cluster(2, timeout=CLUSTER_TIMEOUT)
    yield cluster
    cluster.close(timeout=CLUSTER_TIMEOUT)


@given(n_runs=st.integers(0, 3000), workers=st.integers(1, 16))
def test_guided_batches_cover_every_run_once_shrinking_to_single_runs(n_runs, workers):
    from rvm1.scenarios.sweeps.execute import MAX_BATCH, guided_batch_sizes, make_batches

    sizes = guided_batch_sizes(n_runs, workers)
    assert sum(sizes) == n_runs
    assert all(1 <= b <= a <= MAX_BATCH for a, b in zip(sizes, sizes[1:]))
    if n_runs:
        assert sizes[-1] == 1 and sizes[0] <= max(1, math.ceil(n_runs / (4 * workers)))
    jobs = [(i, "a.fmu" if i % 3 else "b.fmu", f"job{i}") for i in range(n_runs)]
    batches = make_batches(jobs, None, workers)
    for fmu in ("a.fmu", "b.fmu"):
        ran = [i for f, batch in batches if f == fmu for i, _ in batch]
        assert ran == [i for i, f, _ in jobs if f == fmu]     # each once, in order


@pytest.mark.slow
def test_sweep_cluster_workers_run_without_the_profiler_one_thread_each(local_cluster):
    from distributed import Client

    import dask
    from rvm1.scenarios.sweeps.workers import CLUSTER_CONFIG

    with Client(local_cluster, timeout=CLUSTER_TIMEOUT) as client:
        seen = client.run(lambda: {k: dask.config.get(k) for k in CLUSTER_CONFIG})
        preloaded = client.run(lambda: "rvm1.scenarios.loop" in __import__("sys").modules)
        threads = client.nthreads()
    assert len(seen) == 2 and set(threads.values()) == {1}
    assert set(preloaded.values()) == {True}    # the runner is imported before the first task
    for config in seen.values():
        assert config["distributed.worker.profile.enabled"] is False
        assert config == CLUSTER_CONFIG


_FAULTS_OF_A_SECOND_RUN = """
import resource, sys
import numpy as np
from rvm1.scenarios.sweeps.workers import retain_freed_memory
if sys.argv[1] == "retain" and not retain_freed_memory():
    print("unsupported"); sys.exit()

def run():  # a Monte Carlo run's allocations: recorded columns and a sample table
    columns = [np.ones(15001) for _ in range(68)]
    table = np.full((15001, 21), np.nan)
    return sum(c[0] for c in columns) + table.shape[0]

run()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
run()
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt: Linux only")
def test_a_sweep_process_reuses_the_memory_freed_by_one_run_in_the_next():
    import subprocess

    def faults(mode):
        out = subprocess.run([sys.executable, "-c", _FAULTS_OF_A_SECOND_RUN, mode],
                             capture_output=True, text=True, check=True).stdout.strip()
        if out == "unsupported":
            pytest.skip("mallopt unavailable (not glibc)")
        return int(out)

    # 68 x 120 kB + 2.5 MB = 900 pages: glibc's defaults give each back and fault it again
    assert faults("default") > 600
    assert faults("retain") < 50


def test_serial_sweep_writes_a_row_per_run_with_inputs_metrics_and_status(tmp_path):
    path = write_sweep(tmp_path, MC)
    result = sw.run_sweep(path, tmp_path / "out", workers=0, backend=Toy(), progress=False)
    columns, rows = read_rows(result.table)
    assert len(rows) == 20 and [int(r["run_index"]) for r in rows] == list(range(20))
    assert columns[:4] == ("run_index", "kp_scale", "sample", "m[1]")
    for row in rows:
        expected = float(row["kp_scale"]) * float(row["m[3]"]) + 10 * float(row["com[2,1]"])
        assert float(row["rms"]) == expected
        assert row["status"] == "ok" and float(row["wall_time_s"]) >= 0
    assert (tmp_path / "out" / "summary.md").is_file()
    assert (tmp_path / "out" / "figures" / "histograms.png").is_file()


@pytest.mark.slow
def test_dask_sweep_gives_the_serial_table_row_for_row(tmp_path):
    path = write_sweep(tmp_path, MC)
    serial = sw.run_sweep(path, tmp_path / "serial", workers=0, backend=Toy(), progress=False)
    hosts = set()
    parallel = sw.run_sweep(path, tmp_path / "dask", workers=2, backend=Toy(delay=0.01),
                            progress=False, batch_size=3)
    hosts = {row["worker"] for row in parallel.rows}
    assert table_without_wall_time(parallel) == table_without_wall_time(serial)
    assert len(hosts) == 2     # both worker processes took batches


@pytest.mark.slow
def test_a_failing_or_diverging_run_is_recorded_and_the_sweep_goes_on(tmp_path, local_cluster):
    path = write_sweep(tmp_path, '[grid]\nkp_scale = [1.0, 4.0]\nkd_scale = [1.0, 5.0]\n')
    result = sw.run_sweep(path, tmp_path / "out", scheduler=local_cluster.scheduler_address,
                          backend=Toy(), progress=False, batch_size=1)
    by_gains = {(float(r["kp_scale"]), float(r["kd_scale"])): r for r in result.rows}
    assert len(by_gains) == 4 and result.failed == 3
    assert by_gains[(1.0, 1.0)]["status"] == "ok"
    assert by_gains[(4.0, 1.0)]["status"] == "diverged"
    assert "toy divergence at kp_scale=4.0" in by_gains[(4.0, 1.0)]["message"]
    assert by_gains[(4.0, 1.0)]["rms"] != ""          # a diverged run keeps its metrics
    for kp in (1.0, 4.0):
        row = by_gains[(kp, 5.0)]
        assert row["status"] == "error"
        assert row["message"] == "RuntimeError: toy failure at kd_scale=5.0"
    summary = result.summary.read_text()
    assert "## Runs not ok" in summary and "toy failure at kd_scale=5.0" in summary


def test_invalid_perturbation_is_that_runs_recorded_refusal(tmp_path):
    path = write_sweep(tmp_path, 'seed = 5\nsamples = 20\n[[perturb]]\ntarget = "inertia"\n'
                       'links = [3]\nrelative = 0.1\n')
    result = sw.run_sweep(path, tmp_path / "out", workers=0, backend=Toy(), progress=False)
    failed = [r for r in result.rows if r["status"] == "refused"]
    assert len(result.rows) == 20 and 0 < len(failed) < 20
    assert result.refused == len(failed) and result.failed == 0 and result.exit_status == 0
    for row in failed:
        assert "triangle inequality" in row["message"] and row["Ixx[3]"] != ""


@pytest.mark.slow
def test_killing_a_worker_mid_sweep_still_yields_every_row(tmp_path, local_cluster):
    from distributed import Client
    path = write_sweep(tmp_path, MC)
    serial = sw.run_sweep(path, tmp_path / "serial", workers=0, backend=Toy(), progress=False)
    client = Client(local_cluster, timeout=CLUSTER_TIMEOUT)
    killed = {}

    def assassin():
        # Kill a worker while it is executing a batch, so that batch must be re-run.
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not killed:
            for address, keys in client.processing().items():
                if keys and any(k.startswith("run_batch") for k in keys):
                    pids = client.run(os.getpid, workers=[address])
                    killed.update(address=address, pid=pids[address], keys=set(keys))
                    os.kill(pids[address], signal.SIGKILL)
                    break
            time.sleep(0.02)

    thread = threading.Thread(target=assassin, daemon=True)
    try:
        thread.start()
        result = sw.run_sweep(path, tmp_path / "dask", scheduler=local_cluster.scheduler_address,
                              backend=Toy(delay=0.05), progress=False, batch_size=2)
        thread.join(timeout=30)
    finally:
        client.close()
    assert killed, "no worker was caught executing a batch"
    assert table_without_wall_time(result) == table_without_wall_time(serial)
    assert all(row["status"] == "ok" for row in result.rows)
    # No row comes from the killed process: its batch was re-run on a live worker.
    assert all(not row["worker"].endswith(f":{killed['pid']}") for row in result.rows)


@pytest.mark.slow
def test_same_seed_gives_identical_tables_and_another_seed_does_not(tmp_path):
    path = write_sweep(tmp_path, MC)
    other = write_sweep(tmp_path, MC.replace("seed = 7", "seed = 8"), "other.toml")
    a = sw.run_sweep(path, tmp_path / "a", workers=0, backend=Toy(), progress=False)
    b = sw.run_sweep(path, tmp_path / "b", workers=0, backend=Toy(), progress=False)
    c = sw.run_sweep(other, tmp_path / "c", workers=0, backend=Toy(), progress=False)
    assert table_without_wall_time(a) == table_without_wall_time(b)
    assert table_without_wall_time(a) != table_without_wall_time(c)


@pytest.mark.slow
def test_resume_adds_only_the_missing_rows(tmp_path):
    path = write_sweep(tmp_path, MC)
    full = sw.run_sweep(path, tmp_path / "full", workers=0, backend=Toy(), progress=False)
    out = tmp_path / "partial"
    first = sw.run_sweep(path, out, workers=0, backend=Toy(), progress=False)
    # Simulate a sweep stopped half way: keep 7 rows and a line cut short by the crash.
    text = first.table.read_text().splitlines(keepends=True)
    keep = [text[0]] + [text[i] for i in (1, 2, 5, 9, 10, 14, 20)]
    first.table.write_text("".join(keep) + text[3][:15])
    with pytest.raises(SweepError, match="pass --resume"):
        sw.run_sweep(path, out, workers=0, backend=Toy(), progress=False)
    resumed = sw.run_sweep(path, out, workers=0, backend=Toy(), progress=False, resume=True)
    assert resumed.ran == 13
    assert table_without_wall_time(resumed) == table_without_wall_time(full)
    again = sw.run_sweep(path, out, workers=0, backend=Toy(), progress=False, resume=True)
    assert again.ran == 0 and len(again.rows) == 20


def test_resume_reruns_runs_lost_with_their_workers(tmp_path):
    path = write_sweep(tmp_path, MC)
    first = sw.run_sweep(path, tmp_path / "out", workers=0, backend=Toy(), progress=False)
    columns, rows = read_rows(first.table)
    rows[4].update(status="error", message="task lost: KilledWorker: attempted 3 times")
    write_table(first.table, columns, rows)
    resumed = sw.run_sweep(path, tmp_path / "out", workers=0, backend=Toy(), progress=False,
                           resume=True)
    assert resumed.ran == 1 and resumed.failed == 0
    assert table_without_wall_time(resumed) == table_without_wall_time(first)


def test_resume_refuses_an_output_folder_of_another_sweep(tmp_path):
    path = write_sweep(tmp_path, MC)
    other = write_sweep(tmp_path, MC.replace("seed = 7", "seed = 8"), "other.toml")
    sw.run_sweep(path, tmp_path / "out", workers=0, backend=Toy(), progress=False)
    with pytest.raises(SweepError, match="the sweep file or seed changed"):
        sw.run_sweep(other, tmp_path / "out", workers=0, backend=Toy(), progress=False,
                     resume=True)


def test_summary_has_distributions_sensitivity_and_a_gain_heat_map(tmp_path):
    path = write_sweep(tmp_path, 'seed = 2\nsamples = 4\n[grid]\nkp_scale = [0.5, 1.0, 2.0]\n'
                       'kd_scale = [0.5, 1.0]\n[[perturb]]\ntarget = "m[3]"\nrelative = 0.1\n')
    result = sw.run_sweep(path, tmp_path / "out", workers=0, backend=Toy(), progress=False)
    text = result.summary.read_text()
    assert "## Metric distributions" in text and "| rms |  | 24 |" in text
    assert "### rms" in text and "`kp_scale`" in text
    for name in ("histograms", "scatter", "heatmap"):
        assert (tmp_path / "out" / "figures" / f"{name}.png").stat().st_size > 1000
        assert f"figures/{name}.png" in text


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_summary_shows_errors_in_mrad_and_mm_like_the_run_summary(tmp_path):
    from rvm1.scenarios.sweeps.summary import write_summary
    sweep = sw.load_sweep(write_sweep(tmp_path, '[grid]\nrun = ["a", "b"]\nkp_scale = [1.0, 2.0]\n'))
    rows = [{"run": str(k), "kp_scale": str(k), "status": "ok", "message": "",
             "rms_joint_error": str(0.002 * (k + 1)), "max_tool_error": str(0.004 * (k + 1))}
            for k in range(3)]
    text = write_summary(tmp_path / "s.md", sweep, rows, ("rms_joint_error", "max_tool_error"),
                         figures=False).read_text()
    assert "| rms_joint_error | mrad | 3 | 4 |" in text      # mean 0.004 rad
    assert "| max_tool_error | mm | 3 | 8 |" in text         # mean 0.008 m
    assert "base: runs `a`, `b` of" in text and "see grid.run" not in text


def test_progress_draws_no_frames_into_a_log_but_one_estimate_line():
    stream = io.StringIO()
    bar = sw.Progress(10, already=2, stream=stream, label="sweep t", estimate_after=3)
    bar.update(2, 0)
    assert stream.getvalue() == ""
    bar.update(1, 1)
    bar.update(1, 0)
    bar.close()
    text = stream.getvalue()
    assert "\r" not in text and text.count("\n") == 1
    assert text.startswith("sweep t: 3 runs in ") and "more for the 5 left" in text


def test_progress_on_a_terminal_shows_runs_failures_and_no_line_when_quiet():
    stream = _Terminal()
    bar = sw.Progress(10, already=2, stream=stream, label="sweep t")
    bar.update(3, 1)
    bar.close()
    last = stream.getvalue().split("\r")[-1]
    assert "5/10" in last and "failed=1" in last
    quiet = _Terminal()
    bar = sw.Progress(10, stream=quiet, enabled=False, estimate_after=1)
    bar.update(5, 0)
    bar.close()
    assert quiet.getvalue() == ""


# ------------------------------------------------------------- the real scenario runner

PAPER = Path(sw.__file__).resolve().parents[1] / "paper.toml"


@pytest.fixture(scope="session")
def plant_fmu(plant_fmus):
    """The native plant FMU."""
    return plant_fmus("native")


def fmu_sweep(folder: Path, fmu: Path, extra: str = "") -> Path:
    """20 runs of 20 ms: 5 perturbed cad plants x K_P factor {1, 2} x step {0.1, 1} ms.

    The 1 ms step is too long for the paper's K_D (docs/scenario.md): refused, recorded.
    """
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "fmu_sweep.toml"
    path.write_text(f"""[sweep]
scenario = "{PAPER}"
run = "cad"
fmu = "{fmu}"
seed = 3
samples = 5
duration = 0.02
{extra}
[grid]
kp_scale = [1.0, 2.0]
step = [1e-4, 1e-3]
[[perturb]]
target = ["mass", "com"]
relative = 0.1
[[perturb]]
target = "inertia"
relative = 0.1
share = "link"
""")
    return path


@pytest.fixture(scope="module")
def fmu_serial(tmp_path_factory, plant_fmu):
    folder = tmp_path_factory.mktemp("fmu_sweep")
    path = fmu_sweep(folder, plant_fmu)
    return path, sw.run_sweep(path, folder / "serial", workers=0, progress=False)


def test_the_runs_of_a_batch_share_one_fmu_instance_on_either_loop(tmp_path, plant_fmu):
    from rvm1.native import library
    if library() is None:
        pytest.skip("no native library (C compiler) here")
    backend = sweep_backend.RunnerBackend()
    sweep = load_sweep(fmu_sweep(tmp_path, plant_fmu))
    runs = [p for p in backend.prepare(sweep, expand(sweep)) if p.error is None][:2]
    plant = backend.open_plant(runs[0].fmu)
    native = [backend.run(p.job, p.fmu, plant) for p in runs]
    (first,) = plant.values()                       # opened by the first run: the C loop
    python = []                                     # steps the sweep's FMU, not a copy
    for p in runs:
        spec, values = p.job
        python.append(backend.run((spec.replace(loop="python"), values), p.fmu, plant))
    assert list(plant.values()) == [first]          # and every later run reuses it
    backend.close_plant(plant)
    assert not plant
    for (status_n, _, m_n), (status_p, _, m_p) in zip(native, python):
        assert status_n == status_p == "ok"
        assert m_p["rms_joint_error"] == pytest.approx(m_n["rms_joint_error"], rel=1e-9)


@pytest.mark.slow
def test_fmu_sweep_on_two_local_workers_gives_the_serial_table(tmp_path, fmu_serial):
    path, serial = fmu_serial
    parallel = sw.run_sweep(path, tmp_path / "dask", workers=2, progress=False)
    assert len(parallel.rows) == 20
    assert table_without_wall_time(parallel) == table_without_wall_time(serial)
    assert len({r["worker"] for r in parallel.rows if r["status"] == "ok"}) == 2


@pytest.mark.slow     # the fmu_serial fixture builds an FMU and runs a sweep (~14 s)
def test_fmu_sweep_records_refused_steps_with_their_inputs_and_runs_the_rest(fmu_serial):
    _, result = fmu_serial
    for row in result.rows:
        if float(row["step"]) == 1e-3:
            assert row["status"] == "refused"
            assert "communication step 1 ms is too long" in row["message"]
            assert row["m[3]"] != "" and row["Ixx[3]"] != ""
        else:
            assert row["status"] == "ok", row["message"]
            assert 0 < float(row["rms_joint_error"]) < 0.01
            assert float(row["diverged"]) == 0.0
    assert result.refused == 10 and result.failed == 0


@pytest.mark.slow     # the fmu_serial fixture builds an FMU and runs a sweep (~14 s)
def test_a_sweep_row_is_the_runner_run_of_its_perturbed_plant_and_gains(tmp_path, fmu_serial,
                                                                        plant_fmu):
    from rvm1.fmu_interface import robot_from_values
    from rvm1.parameters import to_toml
    from rvm1.scenarios.config import load_scenario
    from rvm1.scenarios import run

    _, result = fmu_serial
    row = next(r for r in result.rows if r["kp_scale"] == "2.0" and r["step"] == "0.0001"
               and r["sample"] == "3")
    values = {k: v for k, v in start_values(load("cad")).items()}
    values.update({k: float(row[k]) for k in values if k in row})
    plant = tmp_path / "plant.toml"
    plant.write_text(to_toml(robot_from_values(values)))
    base = next(s for s in load_scenario(PAPER).runs if s.name == "cad")
    spec = base.replace(plant_params=str(plant), controller_model="cad", fmu=str(plant_fmu),
                        duration=0.02, step=1e-4,
                        controller_params={"Kp": [2 * k for k in (18, 56, 20, 40, 6)],
                                           "Kd": [2, 8, 5, 2, 1]})
    direct = run(spec)
    assert direct.status == "ok"
    for name in ("rms_joint_error", "max_tool_error", "peak_torque[2]"):
        assert float(row[name]) == direct.metrics[name]
    # The perturbation matters: the nominal plant's run differs.
    nominal = run(spec.replace(plant_params="cad"))
    assert nominal.metrics["rms_joint_error"] != direct.metrics["rms_joint_error"]


@pytest.mark.slow
def test_rvm1_sweep_command_runs_serially_and_rejects_a_bad_file(tmp_path, plant_fmu, capsys):
    from rvm1.cli import main
    path = fmu_sweep(tmp_path, plant_fmu)
    text = path.read_text().replace("samples = 5", "samples = 1")
    path.write_text(text)
    # exit status 0: 2 of 4 runs refused by design (their step is too long for the gains),
    # none failed; no progress frames: stderr is not a terminal
    assert main(["sweep", str(path), "--out", str(tmp_path / "out"), "--workers", "0"]) == 0
    out, err = capsys.readouterr()
    assert "4 runs (4 run now, 2 refused, 0 failed)" in out and "\r" not in err
    assert (tmp_path / "out" / TABLE_NAME).is_file() and (tmp_path / "out" / "summary.md").is_file()
    path.write_text(text.replace("kp_scale", "kp"))
    assert main(["sweep", str(path), "--out", str(tmp_path / "bad"), "--workers", "0"]) == 2
    assert "[grid]: unknown key(s) kp" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()


@pytest.mark.slow
def test_pose_axis_moves_the_target_and_an_unreachable_one_is_a_recorded_error(tmp_path,
                                                                              plant_fmu):
    from rvm1.scenarios.config import load_scenario
    from rvm1.scenarios.references import Pose
    from rvm1.scenarios import run

    path = tmp_path / "poses.toml"
    path.write_text(f'[sweep]\nscenario = "{PAPER}"\nrun = "solid"\nfmu = "{plant_fmu}"\n'
                    'duration = 0.02\n[grid]\nfinal_z = [0.0, 5.0]\n')
    result = sw.run_sweep(path, tmp_path / "out", workers=0, progress=False)
    reachable, unreachable = result.rows
    assert unreachable["status"] == "error" and unreachable["message"].startswith("reference:")
    base = next(s for s in load_scenario(PAPER).runs if s.name == "solid")
    direct = run(base.replace(fmu=str(plant_fmu), duration=0.02,
                              final=Pose((0.150, 0.250, 0.0), base.final.rpy_deg)))
    nominal = run(base.replace(fmu=str(plant_fmu), duration=0.02))
    assert reachable["status"] == "ok"
    assert float(reachable["max_tool_error"]) == direct.metrics["max_tool_error"]
    assert direct.metrics["max_tool_error"] != nominal.metrics["max_tool_error"]


def test_shipped_sweep_files_describe_the_requested_studies():
    folder = Path(sw.__file__).resolve().parents[1]
    mc = load_sweep(folder / "montecarlo_cad.toml")
    assert mc.n_runs == 200 and mc.run == "cad" and not mc.grid
    # every mass, CoM coordinate and inertia entry of the five links is perturbed
    assert set(mc.perturbed_variables) == {v for group in GROUPS.values()
                                           for i in range(1, 6) for v in group(i)}
    assert {p.scale for p in mc.perturbations} == {0.1}
    base = {k: v for k, v in start_values(load("cad")).items()
            if not k.startswith(sweep_backend._NOT_PLANT)}
    for point in expand(mc):          # all 200 perturbed plants are physically valid
        values, error = sw.plant_values(base, point.draws)
        assert error is None
        assert all(abs(values[k] - base[k]) <= 0.1 * abs(base[k]) * (1 + 1e-12) for k in base)
    gains = load_sweep(folder / "gains.toml")
    assert gains.grid["run"] == ("cad", "solid") and gains.n_runs == 50
    assert {"kp_scale", "kd_scale"} <= set(gains.grid) and 1.0 in gains.grid["kp_scale"]


def test_heat_map_shows_each_metric_in_its_unit_named_on_the_colour_bar(tmp_path, monkeypatch):
    from types import SimpleNamespace

    from matplotlib.figure import Figure

    from rvm1.scenarios.sweeps import summary as sweep_report
    drawn, save = [], Figure.savefig
    monkeypatch.setattr(Figure, "savefig", lambda fig, *a, **k: (drawn.append(fig), save(fig, *a, **k))[1])
    sweep = SimpleNamespace(grid={"kp_scale": [0.5, 1.0], "kd_scale": [1.0, 2.0]})
    rows = [dict(kp_scale=kp, kd_scale=kd, rms_joint_error=0.01 * kp * kd, status="ok")
            for kp in (0.5, 1.0) for kd in (1.0, 2.0)]
    sweep_report._heatmap(rows, sweep, ("kp_scale", "kd_scale"), ["rms_joint_error"], tmp_path)
    (fig,) = drawn
    (bar,) = [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]
    assert bar.get_ylabel() == "rms_joint_error [mrad]"
    cells = fig.axes[0].images[0].get_array()
    assert float(cells.max()) == pytest.approx(0.01 * 1.0 * 2.0 * 1e3)      # 20 mrad, not 0.02 rad
